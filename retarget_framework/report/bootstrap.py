"""Paired differences over sequences and their percentile bootstrap intervals."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from retarget_framework.errors import InputError
from retarget_framework.report.labels import (
    DEFAULT_CONFIDENCE,
    DEFAULT_MIN_N,
    DEFAULT_RESAMPLES,
    DEFAULT_SEED,
    HIGHER_IS_BETTER,
)


# -- statistics ------------------------------------------------------------------------------
def bootstrap_ci(
    differences: np.ndarray,
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = DEFAULT_SEED,
    confidence: float = DEFAULT_CONFIDENCE,
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``differences`` (n,), sequences resampled.

    Every call with the same seed draws the same resampling indices for the same n, so a
    row's interval does not depend on which other rows were computed.
    """
    d = np.asarray(differences, dtype=np.float64)
    if d.ndim != 1 or d.size == 0 or not np.all(np.isfinite(d)):
        raise InputError(f"bootstrap needs a non-empty 1-D finite array, got shape {d.shape}")
    if resamples < 1 or not 0 < confidence < 1:
        raise InputError(
            f"bootstrap: resamples must be >= 1 and confidence in (0, 1), got "
            f"{resamples} and {confidence}"
        )
    rng = np.random.default_rng(seed)
    index = rng.integers(0, d.size, size=(resamples, d.size))  # (B, n)
    means = d[index].mean(axis=1)  # (B,)
    alpha = 1.0 - confidence
    low, high = np.quantile(means, [alpha / 2.0, 1.0 - alpha / 2.0])
    return float(low), float(high)


def improvement_sign(metric: str) -> float:
    """+1 when a higher value is better, -1 when lower is better."""
    return 1.0 if metric in HIGHER_IS_BETTER else -1.0


def _number(value: Any) -> float:
    if isinstance(value, bool):
        return float(value)
    if isinstance(value, int | float):
        return float(value)
    return float("nan")


@dataclass(frozen=True)
class Pairs:
    """Paired per-sequence values of one metric."""

    sequences: tuple[str, ...]
    baseline: np.ndarray  # (n,)
    variant: np.ndarray  # (n,)


def paired_values(
    baseline: Mapping[str, Mapping[str, Any]],
    variant: Mapping[str, Mapping[str, Any]],
    metric: str,
    variant_metric: str | None = None,
) -> Pairs:
    """Sequences where both sides define the metric (finite), in baseline order."""
    names, b, v = [], [], []
    for name, metrics in baseline.items():
        if name not in variant:
            continue
        x = _number(metrics.get(metric))
        y = _number(variant[name].get(variant_metric or metric))
        if math.isfinite(x) and math.isfinite(y):
            names.append(name)
            b.append(x)
            v.append(y)
    return Pairs(tuple(names), np.array(b, dtype=np.float64), np.array(v, dtype=np.float64))


@dataclass(frozen=True)
class BootstrapSettings:
    resamples: int = DEFAULT_RESAMPLES
    seed: int = DEFAULT_SEED
    confidence: float = DEFAULT_CONFIDENCE
    min_n: int = DEFAULT_MIN_N  # fewer paired sequences: no paired difference, no interval


def comparison_row(
    comparison: str, metric: str, pairs: Pairs, settings: BootstrapSettings
) -> dict[str, Any] | None:
    """One ``report.json`` row, or None when no sequence defines the metric on both sides."""
    n = len(pairs.sequences)
    if n == 0:
        return None
    row: dict[str, Any] = {
        "comparison": comparison,
        "metric": metric,
        "n": n,
        "baseline_mean": float(pairs.baseline.mean()),
        "variant_mean": float(pairs.variant.mean()),
    }
    if n < settings.min_n:
        # Too few pairs for evidence: the means are described, no difference is claimed.
        nan = float("nan")
        refused = f"n = {n} < --min-n {settings.min_n}"
        return {**row, "mean_diff": nan, "ci_low": nan, "ci_high": nan, "refused": refused}
    improvement = improvement_sign(metric) * (pairs.variant - pairs.baseline)  # (n,)
    low, high = bootstrap_ci(improvement, settings.resamples, settings.seed, settings.confidence)
    return {**row, "mean_diff": float(improvement.mean()), "ci_low": low, "ci_high": high}
