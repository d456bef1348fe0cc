"""``retarget-report <sweep dir>``: the paper's tables from a Hydra multirun.

A sweep directory holds one job directory per sweep point, each with ``summary.json``
(per-sequence metrics) and ``.hydra/overrides.yaml`` (what the job changed). Jobs that
differ only in the sequence they ran are merged into one *variant*; a *comparison* is a
pair of variants that differ in one swept override, with every other swept override
equal. Comparisons are paired by sequence (the unit of evidence, as in the paper) and
summarised by the mean paired improvement with a percentile bootstrap interval over
sequences.

Improvement is positive when the variant is better: ``baseline - variant`` for errors
(lower is better), ``variant - baseline`` for the metrics in :data:`HIGHER_IS_BETTER`.
The paper's own comparisons have fixed baselines and named rows, declared by the
experiment presets (``conf/experiment/*.yaml``, ``experiment.comparisons``; a job of a
preset records them in its config); any other swept override is compared against its
first value.

Outputs, in the sweep directory (or ``--out``): ``report.md`` (Tables I-III, task level,
simulation validation, every paired difference, per-sequence metrics), ``report.json``
(a list of rows ``{comparison, metric, n, baseline_mean, variant_mean, mean_diff, ci_low,
ci_high}``) and PNG plots (per-sequence paired differences per comparison; per-frame
error traces of one sequence, read from each job's ``frame_errors.npz``).
"""

from __future__ import annotations

from retarget_framework.report.bootstrap import (
    BootstrapSettings,
    Pairs,
    bootstrap_ci,
    comparison_row,
    improvement_sign,
    paired_values,
)
from retarget_framework.report.cli import Report, build_report, main, render_markdown, write_report
from retarget_framework.report.comparisons import (
    Comparison,
    compared_metrics,
    find_comparisons,
    within_run_rows,
)
from retarget_framework.report.labels import (
    COMPARISONS_KEY,
    DEFAULT_CONFIDENCE,
    DEFAULT_MARGIN_M,
    DEFAULT_MIN_N,
    DEFAULT_RESAMPLES,
    DEFAULT_SEED,
    EXPERIMENT_PACKAGE,
    FIDELITY_METRICS,
    FRAME_ERRORS_NPZ,
    HIGHER_IS_BETTER,
    METRIC_LABELS,
    RECONSTRUCTION_COLUMNS,
    RETARGET_METRICS,
    SEQUENCE_KEYS,
    SMALL_N,
    SMALL_N_MARK,
    TASK_METRICS,
    TEMPORAL_METRICS,
    TRACE_METRICS,
    KnownComparison,
    comparisons_of,
    preset_comparisons,
)
from retarget_framework.report.load import (
    SkippedJob,
    Variant,
    load_sweep,
    parse_overrides,
    skipped_jobs,
    swept_keys,
)
from retarget_framework.report.plots import plot_paired, plot_trace
from retarget_framework.report.tables import (
    GRASP_SUFFIX,
    PER_SEQUENCE_COLUMNS,
    grasp_rows,
    is_grasp_sequence,
    validation_summary,
)

__all__ = [
    "COMPARISONS_KEY",
    "DEFAULT_CONFIDENCE",
    "DEFAULT_MARGIN_M",
    "DEFAULT_MIN_N",
    "DEFAULT_RESAMPLES",
    "DEFAULT_SEED",
    "EXPERIMENT_PACKAGE",
    "FIDELITY_METRICS",
    "FRAME_ERRORS_NPZ",
    "GRASP_SUFFIX",
    "HIGHER_IS_BETTER",
    "METRIC_LABELS",
    "PER_SEQUENCE_COLUMNS",
    "RECONSTRUCTION_COLUMNS",
    "RETARGET_METRICS",
    "SEQUENCE_KEYS",
    "SMALL_N",
    "SMALL_N_MARK",
    "TASK_METRICS",
    "TEMPORAL_METRICS",
    "TRACE_METRICS",
    "BootstrapSettings",
    "Comparison",
    "KnownComparison",
    "Pairs",
    "Report",
    "SkippedJob",
    "Variant",
    "bootstrap_ci",
    "build_report",
    "compared_metrics",
    "comparison_row",
    "comparisons_of",
    "find_comparisons",
    "grasp_rows",
    "improvement_sign",
    "is_grasp_sequence",
    "load_sweep",
    "main",
    "paired_values",
    "parse_overrides",
    "plot_paired",
    "plot_trace",
    "preset_comparisons",
    "render_markdown",
    "skipped_jobs",
    "swept_keys",
    "validation_summary",
    "within_run_rows",
    "write_report",
]
