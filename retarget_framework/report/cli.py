"""The report as a whole and ``retarget-report``'s command line."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from retarget_framework.errors import ConfigError, InputError, RetargetError, choices
from retarget_framework.interrupts import stops_quietly
from retarget_framework.io import (
    atomic_write_json,
    atomic_write_text,
    sequence_folder,
)
from retarget_framework.pipes import quiet_on_closed_stdout
from retarget_framework.report.bootstrap import BootstrapSettings, comparison_row, paired_values
from retarget_framework.report.comparisons import (
    Comparison,
    compared_metrics,
    find_comparisons,
    within_run_rows,
)
from retarget_framework.report.labels import (
    DEFAULT_CONFIDENCE,
    DEFAULT_MIN_N,
    DEFAULT_RESAMPLES,
    DEFAULT_SEED,
    SMALL_N,
    SMALL_N_MARK,
)
from retarget_framework.report.load import SkippedJob, Variant, load_sweep, skipped_jobs, swept_keys
from retarget_framework.report.plots import plot_paired, plot_trace
from retarget_framework.report.tables import (
    _all_differences,
    _headline_table,
    _per_sequence,
    _table,
    _table_i,
    _table_iii,
    _task_table,
    _validation_table,
    grasp_rows,
)


# -- the report ------------------------------------------------------------------------------
@dataclass
class Report:
    variants: list[Variant]
    keys: list[str]
    comparisons: list[Comparison]
    within: list[dict[str, Any]]
    extra_rows: list[dict[str, Any]]
    skipped: list[SkippedJob] = field(default_factory=list)

    @property
    def rows(self) -> list[dict[str, Any]]:
        return [r for c in self.comparisons for r in c.rows] + self.extra_rows + self.within


def build_report(sweep_dir: Path, settings: BootstrapSettings) -> Report:
    """Load a sweep and compute every comparison's rows."""
    variants = load_sweep(sweep_dir)
    keys = swept_keys(variants)
    comparisons = find_comparisons(variants)
    extra: list[dict[str, Any]] = []
    for c in comparisons:
        for metric in compared_metrics(c.baseline.sequences, c.variant.sequences):
            pairs = paired_values(c.baseline.sequences, c.variant.sequences, metric)
            row = comparison_row(c.name, metric, pairs, settings)
            if row is not None:
                c.rows.append(row)
        extra += grasp_rows(c, settings)
    within: list[dict[str, Any]] = []
    if not any(c.table == "III" for c in comparisons):
        # No conditioning sweep: Table III within each configuration (the raw IK commands
        # of the same run are the "before"), as the paper's Table III is.
        for v in variants:
            label = f"Conditioning within run ({v.label(keys)})"
            within += within_run_rows(v, label, settings)
    return Report(variants, keys, comparisons, within, extra, skipped_jobs(sweep_dir))


def render_markdown(
    report: Report, sweep_dir: Path, settings: BootstrapSettings, plots: Sequence[Path]
) -> str:
    lines = [
        f"# Sweep report: {sweep_dir}",
        "",
        f"{sum(len(v.jobs) for v in report.variants)} job(s), {len(report.variants)} "
        f"configuration(s); swept: {', '.join(report.keys) or 'nothing'}. Paired differences "
        f"are over sequences (the unit of evidence) with {int(settings.confidence * 100)}% "
        f"percentile bootstrap intervals ({settings.resamples:,} resamples, seed "
        f"{settings.seed}). Positive = the variant (component added) is better: lower error, "
        "higher agreement.",
        "",
    ]
    if report.skipped:
        lines += [
            f"**{len(report.skipped)} job(s) skipped** (no finished result; every table below "
            "is without them):",
            "",
            *(f"- `{job.path.name}`: {job.reason}" for job in report.skipped),
            "",
        ]
    lines += _table(
        ["Configuration", "Jobs", "Sequences"],
        [
            [v.label(report.keys), ", ".join(p.name for p in v.jobs), len(v.sequences)]
            for v in report.variants
        ],
    )
    lines += _table_i(report.variants, report.keys, report.comparisons)
    table_ii = [c for c in report.comparisons if c.table in ("II", "other")]
    if table_ii:
        lines += ["## Table II — Ablations", ""]
        lines += _headline_table(table_ii)
    lines += _table_iii(report.comparisons, report.within)
    lines += _task_table(report.variants, report.keys, report.extra_rows)
    lines += _validation_table(report.variants, report.keys)
    if report.comparisons:
        lines += _all_differences(report.comparisons)
    lines += _per_sequence(report.variants, report.keys)
    refused = [r for r in report.rows if r.get("refused")]
    small = [r for r in report.rows if not r.get("refused") and r["n"] < SMALL_N]
    if refused or small:
        lines += ["## Small samples", ""]
    if small:
        lines += [
            f"{SMALL_N_MARK} {len(small)} interval(s) come from fewer than {SMALL_N} paired "
            "sequences: a percentile bootstrap covers less than its nominal level at small n, "
            "so read them as indicative.",
            "",
        ]
    if refused:
        lines += [
            f"{len(refused)} row(s) have fewer than {settings.min_n} paired sequences: their "
            "means are shown, no paired difference or interval (`--min-n` lowers the bound).",
            "",
        ]
    if plots:
        lines += ["## Plots", ""]
        lines += [f"![{p.stem}]({p.name})" for p in plots]
        lines.append("")
    return "\n".join(lines)


def write_report(
    sweep_dir: Path,
    out_dir: Path | None = None,
    settings: BootstrapSettings | None = None,
    trace_sequence: str | None = None,
    plots: bool = True,
) -> list[Path]:
    """Write ``report.md``, ``report.json`` and the plots; return the paths written."""
    settings = settings or BootstrapSettings()
    sweep_dir = Path(sweep_dir)
    out_dir = Path(out_dir) if out_dir is not None else sweep_dir
    report = build_report(sweep_dir, settings)
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    if plots:
        for c in report.comparisons:
            path = plot_paired(c, settings, out_dir / f"paired_{c.slug}.png")
            if path is not None:
                written.append(path)
            common = [s for s in c.baseline.sequences if s in c.variant.sequences]
            if trace_sequence is not None and trace_sequence not in common:
                raise InputError(
                    f"--trace-sequence {trace_sequence!r} is not in both sides of "
                    f"{c.name!r}; sequences there: {choices(common)}"
                )
            sequence = trace_sequence or (common[0] if common else None)
            if sequence is not None:
                trace_png = out_dir / f"trace_{c.slug}_{sequence_folder(sequence)}.png"
                path = plot_trace(c, sequence, trace_png, report.keys)
                if path is not None:
                    written.append(path)
    md = render_markdown(report, sweep_dir, settings, written)
    written.append(atomic_write_text(out_dir / "report.md", md))
    written.append(atomic_write_json(out_dir / "report.json", report.rows))
    return written


@quiet_on_closed_stdout
@stops_quietly("retarget-report")
def main(argv: list[str] | None = None) -> None:
    """Entry point of ``retarget-report``."""
    parser = argparse.ArgumentParser(
        prog="retarget-report",
        description="The paper's tables (paired bootstrap over sequences) from a sweep.",
    )
    parser.add_argument("sweep_dir", type=Path, help="a `retarget -m` sweep directory")
    parser.add_argument(
        "--out", type=Path, default=None, help="output directory (default: sweep_dir)"
    )
    parser.add_argument("--resamples", type=int, default=DEFAULT_RESAMPLES)
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED)
    parser.add_argument("--confidence", type=float, default=DEFAULT_CONFIDENCE)
    parser.add_argument(
        "--trace-sequence", default=None, help="sequence of the per-frame traces (default: first)"
    )
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    parser.add_argument(
        "--min-n",
        type=int,
        default=DEFAULT_MIN_N,
        help=f"fewest paired sequences for a paired difference and interval (default "
        f"{DEFAULT_MIN_N})",
    )
    args = parser.parse_args(argv)
    if args.min_n < 1:
        parser.error(f"--min-n must be >= 1, got {args.min_n}")
    for job in skipped_jobs(args.sweep_dir):
        print(f"warning: skipped job {job.path}: {job.reason}", file=sys.stderr)
    try:
        written = write_report(
            args.sweep_dir,
            args.out,
            BootstrapSettings(args.resamples, args.seed, args.confidence, args.min_n),
            args.trace_sequence,
            plots=not args.no_plots,
        )
    except RetargetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        # As `retarget`: 2 for usage (a wrong option), 1 for what was read or written.
        sys.exit(2 if isinstance(exc, ConfigError) else 1)
    for path in written:
        print(path)
