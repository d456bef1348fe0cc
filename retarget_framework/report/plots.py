"""The report's PNG plots: per-sequence paired differences and per-frame traces."""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from retarget_framework.io import (
    atomic_write_bytes,
    prepare_matplotlib,
)
from retarget_framework.report.bootstrap import BootstrapSettings, improvement_sign, paired_values
from retarget_framework.report.comparisons import Comparison
from retarget_framework.report.labels import FRAME_ERRORS_NPZ, TRACE_METRICS
from retarget_framework.report.tables import _label, _row_for


# -- plots -----------------------------------------------------------------------------------
def _save_png(figure: Any, path: Path) -> Path:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110)
    return atomic_write_bytes(path, buffer.getvalue())


def plot_paired(comparison: Comparison, settings: BootstrapSettings, path: Path) -> Path | None:
    """Per-sequence paired improvements of the headline metrics, with mean and CI band."""
    prepare_matplotlib()
    from matplotlib.figure import Figure

    panels = []
    for metric in comparison.headline:
        pairs = paired_values(comparison.baseline.sequences, comparison.variant.sequences, metric)
        row = _row_for(comparison, metric)
        if row is not None and not row.get("refused"):
            panels.append((metric, pairs, row))
    if not panels:
        return None
    fig = Figure(figsize=(7.0, 2.4 * len(panels)), layout="constrained")
    axes = fig.subplots(len(panels), 1, squeeze=False)[:, 0]
    for ax, (metric, pairs, row) in zip(axes, panels, strict=True):
        improvement = improvement_sign(metric) * (pairs.variant - pairs.baseline)
        x = np.arange(len(pairs.sequences))
        ax.bar(x, improvement, color=["tab:green" if d >= 0 else "tab:red" for d in improvement])
        ax.axhline(row["mean_diff"], color="black", lw=1.0, label="mean")
        ax.axhspan(row["ci_low"], row["ci_high"], color="grey", alpha=0.3, label="95% CI")
        ax.axhline(0.0, color="grey", lw=0.5)
        ax.set_xticks(x, pairs.sequences, rotation=45, ha="right", fontsize=7)
        ax.set_ylabel("improvement")
        ax.set_title(f"{comparison.name}: {_label(metric)} (n={row['n']})", fontsize=9)
        ax.legend(fontsize=7, loc="best")
    return _save_png(fig, path)


def _frame_series(sequence_dir: Path) -> dict[str, np.ndarray] | None:
    path = sequence_dir / FRAME_ERRORS_NPZ
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as npz:
        return {k: np.asarray(npz[k]) for k in npz.files}


def plot_trace(
    comparison: Comparison, sequence: str, path: Path, keys: Sequence[str] = ()
) -> Path | None:
    """Per-frame retargeting errors of one sequence, baseline vs variant (mean over arms)."""
    prepare_matplotlib()
    from matplotlib.figure import Figure

    dirs = [v.sequence_dirs.get(sequence) for v in (comparison.baseline, comparison.variant)]
    if any(d is None for d in dirs):
        return None
    series = [_frame_series(d) for d in dirs if d is not None]
    if any(s is None for s in series):
        return None
    fig = Figure(figsize=(7.0, 2.2 * len(TRACE_METRICS)), layout="constrained")
    axes = fig.subplots(len(TRACE_METRICS), 1, squeeze=False, sharex=True)[:, 0]
    for ax, metric in zip(axes, TRACE_METRICS, strict=True):
        labels = (
            f"baseline ({comparison.baseline.label(keys)})",
            f"variant ({comparison.variant.label(keys)})",
        )
        for label, s in zip(labels, series, strict=True):
            assert s is not None
            values = s.get(metric)
            if values is None:
                continue
            fps = float(s.get("fps", np.array(1.0)))
            scored = np.isfinite(values)
            # Mean over the arms scored in each frame; frames with none stay NaN.
            trace = np.where(
                scored.any(axis=1),
                np.nansum(values, axis=1) / np.maximum(scored.sum(axis=1), 1),
                np.nan,
            )
            ax.plot(np.arange(trace.size) / fps, trace, label=label, lw=1.0)
        ax.set_ylabel(metric.removeprefix("retarget.").replace("_deg", " [°]"))
        ax.legend(fontsize=7)
    axes[0].set_title(f"{comparison.name}: per-frame errors of {sequence!r}", fontsize=9)
    axes[-1].set_xlabel("time [s]")
    return _save_png(fig, path)
