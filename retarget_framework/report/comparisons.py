"""Which variants are compared: the declared comparisons, then one per other swept value."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from retarget_framework.report.bootstrap import BootstrapSettings, comparison_row, paired_values
from retarget_framework.report.labels import (
    _NOT_COMPARED,
    RETARGET_METRICS,
    TEMPORAL_METRICS,
    preset_comparisons,
)
from retarget_framework.report.load import Variant, swept_keys


# -- comparisons -----------------------------------------------------------------------------
@dataclass
class Comparison:
    name: str
    key: str
    baseline: Variant
    variant: Variant
    headline: tuple[str, ...]
    table: str
    rows: list[dict[str, Any]] = field(default_factory=list)

    @property
    def slug(self) -> str:
        return re.sub(r"[^a-z0-9]+", "_", self.name.lower()).strip("_")


def find_comparisons(variants: Sequence[Variant]) -> list[Comparison]:
    """Every baseline/variant pair that differs in exactly one swept override."""
    swept = swept_keys(variants)
    # The jobs' own declarations (a preset's, recorded in each job's config) first, then
    # the installed presets'.
    declared = [c for v in variants for c in v.comparisons] + list(preset_comparisons())
    known_comparisons = list(dict.fromkeys(declared))
    found: list[Comparison] = []
    for key in swept:
        others = [k for k in swept if k != key]
        contexts: dict[tuple[str | None, ...], list[Variant]] = {}
        for v in variants:
            contexts.setdefault(tuple(v.overrides.get(k) for k in others), []).append(v)
        for context, members in contexts.items():
            by_value: dict[str, Variant] = {}
            for v in members:
                by_value.setdefault(v.overrides.get(key, "<default>"), v)
            suffix = ""
            if others:
                suffix = (
                    " (" + ", ".join(f"{k}={c}" for k, c in zip(others, context, strict=True)) + ")"
                )
            known = [c for c in known_comparisons if c.key == key]
            if known:
                for spec in known:
                    if spec.baseline in by_value and spec.variant in by_value:
                        found.append(
                            Comparison(
                                spec.name + suffix,
                                key,
                                by_value[spec.baseline],
                                by_value[spec.variant],
                                spec.headline,
                                spec.table,
                            )
                        )
                if any(
                    c.key == key and c.baseline in by_value and c.variant in by_value for c in known
                ):
                    continue
            values = list(by_value)
            for value in values[1:]:
                found.append(
                    Comparison(
                        f"{key}: {values[0]} → {value}{suffix}",
                        key,
                        by_value[values[0]],
                        by_value[value],
                        RETARGET_METRICS,
                        "other",
                    )
                )
    return found


def compared_metrics(
    a: Mapping[str, Mapping[str, Any]], b: Mapping[str, Mapping[str, Any]]
) -> list[str]:
    keys: set[str] = set()
    for metrics in (*a.values(), *b.values()):
        keys.update(k for k, v in metrics.items() if isinstance(v, int | float))
    return sorted(k for k in keys if not _NOT_COMPARED.match(k))


def within_run_rows(
    variant: Variant, label: str, settings: BootstrapSettings
) -> list[dict[str, Any]]:
    """Table III within one configuration: ``temporal.*_before`` vs ``temporal.*``."""
    rows = []
    for _, metric in TEMPORAL_METRICS:
        pairs = paired_values(variant.sequences, variant.sequences, metric + "_before", metric)
        row = comparison_row(label, metric, pairs, settings)
        if row is not None:
            rows.append(row)
    return rows
