"""The report's markdown tables (Tables I-III, task level, validation, per sequence)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from retarget_framework.report.bootstrap import (
    BootstrapSettings,
    _number,
    comparison_row,
    paired_values,
)
from retarget_framework.report.comparisons import Comparison
from retarget_framework.report.labels import (
    FIDELITY_METRICS,
    METRIC_LABELS,
    RECONSTRUCTION_COLUMNS,
    RETARGET_METRICS,
    SMALL_N,
    SMALL_N_MARK,
    TASK_METRICS,
    TEMPORAL_METRICS,
)
from retarget_framework.report.load import Variant


# -- markdown --------------------------------------------------------------------------------
def _fmt(x: float, digits: int = 3) -> str:
    return f"{x:.{digits}f}" if math.isfinite(x) else "n/a"


def _ci(row: Mapping[str, Any]) -> str:
    if row.get("refused"):
        return f"no interval ({row['refused']})"
    text = f"{_fmt(row['mean_diff'])} [{_fmt(row['ci_low'])}, {_fmt(row['ci_high'])}]"
    return f"{text} {SMALL_N_MARK}" if row["n"] < SMALL_N else text


def _table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return [*lines, ""]


def _mean(values: Iterable[Any]) -> float:
    x = np.array([_number(v) for v in values], dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else float("nan")


def _row_for(comparison: Comparison, metric: str) -> dict[str, Any] | None:
    return next((r for r in comparison.rows if r["metric"] == metric), None)


def _label(metric: str) -> str:
    return METRIC_LABELS.get(metric, metric)


def _table_i(
    variants: Sequence[Variant], keys: Sequence[str], comps: Sequence[Comparison]
) -> list[str]:
    has = any(
        k.startswith("reconstruction.hand_2d")
        for v in variants
        for m in v.sequences.values()
        for k in m
    )
    if not has and not any(c.table in ("I", "repair") for c in comps):
        return []
    lines = ["## Table I — Human reconstruction", ""]
    header = ["Variant", *[h for h, _ in RECONSTRUCTION_COLUMNS], "Round-trip outliers (sum)", "N"]
    rows = []
    for v in variants:
        seqs = v.sequences.values()
        cells = [_fmt(_mean(m.get(k) for m in seqs)) for _, k in RECONSTRUCTION_COLUMNS]
        outliers = [_number(m.get("reconstruction.roundtrip_outliers_after")) for m in seqs]
        total = sum(x for x in outliers if math.isfinite(x))
        rows.append([v.label(keys), *cells, f"{total:.0f}", len(v.sequences)])
    lines += _table(header, rows)
    for table, title in (
        ("I", "Paired improvement of the unified reconstruction"),
        ("repair", "Model-space hand repair"),
    ):
        chosen = [c for c in comps if c.table == table]
        if chosen:
            lines += [f"### {title}", ""]
            lines += _headline_table(chosen)
    return lines


def _headline_table(comps: Sequence[Comparison]) -> list[str]:
    rows = []
    for c in comps:
        for metric in c.headline:
            row = _row_for(c, metric)
            if row is None:
                rows.append(
                    [c.name, _label(metric), 0, "n/a", "n/a", "not defined on any sequence"]
                )
            else:
                rows.append(
                    [
                        c.name,
                        _label(metric),
                        row["n"],
                        _fmt(row["baseline_mean"]),
                        _fmt(row["variant_mean"]),
                        _ci(row),
                    ]
                )
    header = ["Component", "Metric", "N", "Baseline", "Variant", "Paired improvement [95% CI]"]
    return _table(header, rows)


def _table_iii(comps: Sequence[Comparison], within: Sequence[dict[str, Any]]) -> list[str]:
    gaussian = [c for c in comps if c.table == "III"]
    lines = ["## Table III — Temporal conditioning", ""]
    header = ["Comparison", "Metric", "N", "Before", "Conditioned", "Paired reduction [95% CI]"]
    rows = []
    default = [m for _, m in TEMPORAL_METRICS]
    source = [
        (c.name, _row_for(c, m))
        for c in gaussian
        for m in ([k for k in c.headline if k.startswith("temporal.")] or default)
    ]
    source += [(r["comparison"], r) for r in within]
    labels = {m: h for h, m in TEMPORAL_METRICS}
    for name, row in source:
        if row is None:
            continue
        rows.append(
            [
                name,
                labels.get(row["metric"]) or _label(row["metric"]),
                row["n"],
                _fmt(row["baseline_mean"]),
                _fmt(row["variant_mean"]),
                _ci(row),
            ]
        )
    if not rows:
        return []
    lines += _table(header, rows)
    for c in gaussian:
        lines += [
            f"Geometric fidelity change with conditioning ({c.name}; variant − baseline, "
            "positive = larger error):",
            "",
        ]
        frows = []
        for metric in FIDELITY_METRICS:
            row = _row_for(c, metric)
            if row is not None:
                change = -row["mean_diff"]
                frows.append(
                    [
                        _label(metric),
                        row["n"],
                        _fmt(change),
                        f"[{_fmt(-row['ci_high'])}, {_fmt(-row['ci_low'])}]",
                    ]
                )
        lines += _table(["Metric", "N", "Change", "95% CI"], frows)
    return lines


def is_grasp_sequence(metrics: Mapping[str, Any]) -> bool:
    """A reach-to-grasp sequence: its task metrics are defined."""
    return math.isfinite(_number(metrics.get("task.wrist_disp_final_mm")))


GRASP_SUFFIX = " [reach-to-grasp]"


def grasp_rows(comparison: Comparison, settings: BootstrapSettings) -> list[dict[str, Any]]:
    """Retargeting and task metrics paired over the reach-to-grasp sequences only."""
    grasp = {s: m for s, m in comparison.baseline.sequences.items() if is_grasp_sequence(m)}
    if not grasp:
        return []
    rows = []
    for metric in (*RETARGET_METRICS, *TASK_METRICS):
        pairs = paired_values(grasp, comparison.variant.sequences, metric)
        row = comparison_row(comparison.name + GRASP_SUFFIX, metric, pairs, settings)
        if row is not None:
            rows.append(row)
    return rows


def _task_table(
    variants: Sequence[Variant], keys: Sequence[str], rows: Sequence[dict[str, Any]]
) -> list[str]:
    if not any(is_grasp_sequence(m) for v in variants for m in v.sequences.values()):
        return []
    lines = ["## Task level — reach-to-grasp", ""]
    metrics = (*RETARGET_METRICS, *TASK_METRICS)
    table = []
    for v in variants:
        grasp = [m for m in v.sequences.values() if is_grasp_sequence(m)]
        means = [_fmt(_mean(m.get(k) for m in grasp), 2) for k in metrics]
        table.append([v.label(keys), len(grasp), *means])
    lines += _table(["Variant", "N", *[_label(k) for k in metrics]], table)
    chosen = [r for r in rows if r["comparison"].endswith(GRASP_SUFFIX)]
    if chosen:
        lines += ["Paired over the reach-to-grasp sequences:", ""]
        lines += _table(
            ["Component", "Metric", "N", "Baseline", "Variant", "Paired improvement [95% CI]"],
            [
                [
                    r["comparison"].removesuffix(GRASP_SUFFIX),
                    _label(r["metric"]),
                    r["n"],
                    _fmt(r["baseline_mean"]),
                    _fmt(r["variant_mean"]),
                    _ci(r),
                ]
                for r in chosen
            ],
        )
    return lines


def validation_summary(variant: Variant) -> dict[str, Any]:
    """Counts of sequences passing each playback check, and the smallest clearance [m]."""
    seqs = list(variant.sequences.values())
    clearance = [_number(m.get("validation.min_clearance_m")) for m in seqs]
    finite_clearance = [c for c in clearance if math.isfinite(c)]
    return {
        "sequences": len(seqs),
        "finite": sum(_number(m.get("validation.finite")) == 1.0 for m in seqs),
        "zero_violations": sum(
            _number(m.get("validation.joint_limit_violations")) == 0 for m in seqs
        ),
        "clearance_ok": sum(c >= variant.margin_m for c in clearance if math.isfinite(c)),
        "min_clearance_m": min(finite_clearance) if finite_clearance else float("nan"),
        "margin_m": variant.margin_m,
    }


def _validation_table(variants: Sequence[Variant], keys: Sequence[str]) -> list[str]:
    lines = [
        "## Simulation validation — kinematic playback",
        "",
        "Sequences passing each check (clearance: every frame's cross-arm distance at least "
        "the margin).",
        "",
    ]
    rows = []
    for v in variants:
        s = validation_summary(v)
        rows.append(
            [
                v.label(keys),
                s["sequences"],
                s["finite"],
                s["zero_violations"],
                f"{s['clearance_ok']} (margin {s['margin_m'] * 1e3:.0f} mm)",
                _fmt(s["min_clearance_m"] * 1e3, 1),
            ]
        )
    header = [
        "Variant",
        "N",
        "Finite",
        "Zero limit violations",
        "Clearance OK",
        "Min clearance (mm)",
    ]
    return lines + _table(header, rows)


PER_SEQUENCE_COLUMNS = (
    ("frames", "frames"),
    ("upper arm °", "retarget.upper_arm_deg_mean"),
    ("forearm °", "retarget.forearm_deg_mean"),
    ("bend dir °", "retarget.elbow_bend_dir_deg_mean"),
    ("flexion °", "retarget.elbow_flexion_deg_mean"),
    ("palm °", "retarget.palm_deg_mean"),
    ("wrist sep", "retarget.wrist_sep_err"),
    ("height order", "retarget.height_order_agreement"),
    ("max step °", "temporal.max_joint_step_deg"),
    ("max 2nd diff", "temporal.max_second_diff_deg"),
    ("approach °", "task.wrist_approach_deg"),
    ("disp onset mm", "task.wrist_disp_onset_mm"),
    ("disp final mm", "task.wrist_disp_final_mm"),
    ("min clearance mm", "validation.min_clearance_m"),
)


def _per_sequence(variants: Sequence[Variant], keys: Sequence[str]) -> list[str]:
    lines = ["## Per-sequence metrics", ""]
    for v in variants:
        lines += [f"### {v.label(keys)}", ""]
        rows = []
        for name, m in v.sequences.items():
            cells = []
            for _, key in PER_SEQUENCE_COLUMNS:
                x = _number(m.get(key))
                if key == "validation.min_clearance_m":
                    x *= 1e3
                cells.append(f"{x:.0f}" if key == "frames" else _fmt(x, 2))
            rows.append([name, *cells])
        lines += _table(["Sequence", *[h for h, _ in PER_SEQUENCE_COLUMNS]], rows)
        lines += [f"- note: {note}" for note in v.notes]
    return lines


def _all_differences(comps: Sequence[Comparison]) -> list[str]:
    lines = ["## Every paired difference", ""]
    for c in comps:
        lines += [f"### {c.name}", ""]
        lines += _table(
            ["Metric", "N", "Baseline", "Variant", "Paired improvement [95% CI]"],
            [
                [r["metric"], r["n"], _fmt(r["baseline_mean"]), _fmt(r["variant_mean"]), _ci(r)]
                for r in c.rows
            ],
        )
    return lines
