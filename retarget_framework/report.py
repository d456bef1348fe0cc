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

import argparse
import functools
import io
import math
import re
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from retarget_framework.errors import ConfigError, InputError, RetargetError, choices
from retarget_framework.interrupts import stops_quietly
from retarget_framework.io import (
    INCOMPLETE_MARKER,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    loads_json,
    prepare_matplotlib,
    sequence_folder,
)
from retarget_framework.pipes import quiet_on_closed_stdout

DEFAULT_RESAMPLES = 20_000  # the paper's bootstrap size
DEFAULT_SEED = 0
DEFAULT_CONFIDENCE = 0.95
# Fewer paired sequences than this and a comparison gets no interval (--min-n): a percentile
# bootstrap over 2 sequences resamples 3 distinct means, over 1 a single one (zero width).
DEFAULT_MIN_N = 5
# Intervals from fewer paired sequences than this are marked: the percentile bootstrap's
# coverage falls below the nominal level for small n (it ignores the t quantile's width).
SMALL_N = 10
SMALL_N_MARK = "‡"
DEFAULT_MARGIN_M = 0.02  # clearance margin when a job's config does not say [m]
FRAME_ERRORS_NPZ = "frame_errors.npz"

HIGHER_IS_BETTER = frozenset(
    {
        "retarget.height_order_agreement",
        "hands.state_accuracy",
        "validation.finite",
        "validation.clearance_ok_fraction",
        "validation.min_clearance_m",
        "timing.frames_per_second",
    }
)
# Not metrics of the method: bookkeeping and wall-clock time (machine-dependent).
_NOT_COMPARED = re.compile(r"^(timing\.|frames$|sequence$|hands\.grasp_onset_frame$)")
# Overrides that select which sequences a job ran rather than how: not part of a variant.
SEQUENCE_KEYS = frozenset({"observer.sequence", "output.dir", "progress"})

TRACE_METRICS = ("retarget.upper_arm_deg", "retarget.forearm_deg", "retarget.palm_deg")
RETARGET_METRICS = (
    "retarget.upper_arm_deg_mean",
    "retarget.forearm_deg_mean",
    "retarget.elbow_bend_dir_deg_mean",
    "retarget.elbow_flexion_deg_mean",
    "retarget.palm_deg_mean",
)
TASK_METRICS = ("task.wrist_approach_deg", "task.wrist_disp_onset_mm", "task.wrist_disp_final_mm")
TEMPORAL_METRICS = (
    ("Max joint step (deg)", "temporal.max_joint_step_deg"),
    ("P95 2nd difference (deg/frame²)", "temporal.p95_second_diff_deg"),
    ("Max 2nd difference (deg/frame²)", "temporal.max_second_diff_deg"),
)
FIDELITY_METRICS = (
    "retarget.upper_arm_deg_mean",
    "retarget.forearm_deg_mean",
    "retarget.palm_deg_mean",
)
RECONSTRUCTION_COLUMNS = (
    ("Hand 2-D mean (px)", "reconstruction.hand_2d_px_mean"),
    ("Hand 2-D P95 (px)", "reconstruction.hand_2d_px_p95"),
    ("Local 3-D mean", "reconstruction.local_3d_mean"),
    ("Local 3-D P95", "reconstruction.local_3d_p95"),
    ("2nd-order mean (mm/f²)", "reconstruction.accel_mm_mean"),
    ("2nd-order P95", "reconstruction.accel_mm_p95"),
    ("2nd-order max", "reconstruction.accel_mm_max"),
)
METRIC_LABELS = {
    "retarget.upper_arm_deg_mean": "Upper-arm error (°)",
    "retarget.forearm_deg_mean": "Forearm error (°)",
    "retarget.elbow_bend_dir_deg_mean": "Elbow bending-direction error (°)",
    "retarget.elbow_flexion_deg_mean": "Elbow flexion error (°)",
    "retarget.palm_deg_mean": "Palm error (°)",
    "retarget.wrist_sep_err": "Wrist separation",
    "retarget.height_order_agreement": "Height-order agreement",
    "task.wrist_approach_deg": "Wrist approach direction (°)",
    "task.wrist_disp_onset_mm": "Wrist displacement at onset (mm)",
    "task.wrist_disp_final_mm": "Wrist displacement at final frame (mm)",
    "reconstruction.hand_2d_px_mean": "Hand 2-D error (px)",
    "reconstruction.local_3d_mean": "Local 3-D residual",
    "reconstruction.accel_mm_mean": "2nd-order displacement (mm/frame²)",
    "reconstruction.roundtrip_outliers_after": "Round-trip outliers",
    "temporal.max_joint_step_deg_before": "Max joint step of the IK (deg)",
    "temporal.p95_joint_step_deg_before": "P95 joint step of the IK (deg)",
    "temporal.p95_joint_step_deg": "P95 joint step (deg)",
    **{
        f"{prefix}.{stem}_deg_mean": f"{label} vs truth, {frame} (°)"
        for prefix, frame in (("truth", "torso frame"), ("truth.camera", "camera axes"))
        for stem, label in (
            ("upper_arm", "Upper arm"),
            ("forearm", "Forearm"),
            ("elbow_bend_dir", "Elbow bending direction"),
            ("palm", "Palm"),
        )
    },
    **{key: label for label, key in TEMPORAL_METRICS},
}


@dataclass(frozen=True)
class KnownComparison:
    """One of the paper's comparisons: swept override ``key``, baseline → variant."""

    name: str
    key: str
    baseline: str
    variant: str
    headline: tuple[str, ...]  # Table rows, in order
    table: str  # "I", "repair", "II" or "III"


EXPERIMENT_PACKAGE = "retarget_conf"  # the experiment presets: <package>/experiment/*.yaml
COMPARISONS_KEY = "experiment.comparisons"  # where a preset declares its comparisons


def comparisons_of(cfg: Any, source: str) -> list[KnownComparison]:
    """The comparisons a config declares at ``experiment.comparisons`` (an experiment
    preset, or a job's recorded config that used one): name -> {name, key, baseline,
    variant, table, headline}. ``source`` names the file in errors."""
    from omegaconf import OmegaConf

    node = OmegaConf.select(cfg, COMPARISONS_KEY, default=None)
    if node is None:
        return []
    declared = OmegaConf.to_container(node)
    if not isinstance(declared, dict):
        raise InputError(f"{source}: {COMPARISONS_KEY} should map names to comparisons")
    found = []
    fields = ("name", "key", "baseline", "variant", "table", "headline")
    for slug, spec in declared.items():
        if not (isinstance(spec, dict) and set(fields) <= set(spec)):
            raise InputError(
                f"{source}: {COMPARISONS_KEY}.{slug!s} needs the fields {', '.join(fields)}"
            )
        found.append(
            KnownComparison(
                str(spec["name"]),
                str(spec["key"]),
                _normalise(str(spec["baseline"])),
                _normalise(str(spec["variant"])),
                tuple(str(h) for h in spec["headline"]),
                str(spec["table"]),
            )
        )
    return found


@functools.cache
def preset_comparisons() -> tuple[KnownComparison, ...]:
    """The comparisons the installed experiment presets declare (``+experiment=...``), so a
    sweep of the same override without the preset gets the same named rows."""
    from importlib.resources import files

    from omegaconf import OmegaConf

    folder = files(EXPERIMENT_PACKAGE).joinpath("experiment")
    found: list[KnownComparison] = []
    for entry in sorted(folder.iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".yaml"):
            found += comparisons_of(OmegaConf.create(entry.read_text()), entry.name)
    return tuple(found)


# -- loading ---------------------------------------------------------------------------------
@dataclass
class Variant:
    """Jobs of a sweep with the same overrides (apart from the sequence selection)."""

    overrides: dict[str, str]  # normalised key -> value
    jobs: list[Path] = field(default_factory=list)
    sequences: dict[str, dict[str, Any]] = field(default_factory=dict)  # name -> metrics
    sequence_dirs: dict[str, Path] = field(default_factory=dict)
    margin_m: float = DEFAULT_MARGIN_M
    notes: list[str] = field(default_factory=list)
    comparisons: list[KnownComparison] = field(default_factory=list)  # its config declares

    def label(self, keys: Iterable[str]) -> str:
        parts = [f"{k}={self.overrides.get(k, '<default>')}" for k in keys]
        return ", ".join(parts) if parts else "(single configuration)"


def _normalise(value: str) -> str:
    return value.lower() if value.lower() in ("true", "false", "null", "none") else value


def parse_overrides(lines: Sequence[str]) -> dict[str, str]:
    """Hydra override strings -> {key: value}, ``+``/``++`` prefixes dropped.

    Deletions (``~key``) are kept as ``{"~key": ""}`` so they still distinguish variants.
    """
    out: dict[str, str] = {}
    for line in lines:
        text = str(line).strip()
        if text.startswith("~"):
            out[text.split("=", 1)[0]] = ""
            continue
        key, sep, value = text.lstrip("+").partition("=")
        if not sep:
            continue
        if key.startswith("hydra.") or key.startswith("hydra/"):
            continue
        out[key] = _normalise(value)
    return out


def _job_dirs(sweep_dir: Path) -> list[Path]:
    if (sweep_dir / "summary.json").is_file():
        return [sweep_dir]
    found = sorted(
        {p.parent for p in sweep_dir.glob("*/summary.json")}
        | {p.parent for p in sweep_dir.glob("*/*/summary.json")}
    )

    def order(path: Path) -> tuple[int, str]:
        rel = path.relative_to(sweep_dir).parts[0]
        return (int(rel), str(path)) if rel.isdigit() else (sys.maxsize, str(path))

    return sorted(found, key=order)


@dataclass(frozen=True)
class SkippedJob:
    """A job of the sweep with no ``summary.json``: not in any table."""

    path: Path
    reason: str


def skipped_jobs(sweep_dir: Path) -> list[SkippedJob]:
    """The sweep's job directories that hold no finished result, with why: unfinished
    (its ``INCOMPLETE`` marker, which names the sequences it completed) or failed (a job
    directory without a summary or a marker). A job is a numbered sub-directory or one
    holding a Hydra record or a marker."""
    sweep_dir = Path(sweep_dir)
    if (sweep_dir / "summary.json").is_file() or not sweep_dir.is_dir():
        return []
    out = []
    for child in sorted(
        sweep_dir.iterdir(), key=lambda p: (not p.name.isdigit(), len(p.name), p.name)
    ):
        if not child.is_dir() or (child / "summary.json").is_file():
            continue
        if any(child.glob("*/summary.json")):
            continue  # a job whose summary lies one level down
        marker = child / INCOMPLETE_MARKER
        if marker.is_file():
            try:
                first = marker.read_text(errors="replace").strip().splitlines()[0]
            except (OSError, IndexError):
                first = "its INCOMPLETE marker is unreadable"
            out.append(SkippedJob(child, f"unfinished: {first}"))
        elif child.name.isdigit() or (child / ".hydra").is_dir():
            out.append(SkippedJob(child, "failed or still running: no summary.json, no marker"))
    return out


def _load_json(path: Path) -> Any:
    try:
        return loads_json(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read {path}: {exc}") from exc


def _sequence_folder(name: str, directories: Any) -> str:
    """A sequence's folder in its job: as ``summary.json`` records it, or by the writer's
    rule for summaries from before the record (a recorded folder that is not one safe
    path component is not followed)."""
    folder = directories.get(name) if isinstance(directories, dict) else None
    if isinstance(folder, str) and sequence_folder(folder) == folder:
        return folder
    return sequence_folder(name)


def _job_config(job: Path) -> tuple[dict[str, str], float, list[KnownComparison]]:
    """(overrides, clearance margin [m], declared comparisons) of a job from its ``.hydra``
    directory."""
    from omegaconf import OmegaConf

    overrides: dict[str, str] = {}
    margin = DEFAULT_MARGIN_M
    comparisons: list[KnownComparison] = []
    hydra_dir = job / ".hydra"
    if not hydra_dir.is_dir():
        hydra_dir = job.parent / ".hydra"  # a job whose summary lies one level down
    overrides_file = hydra_dir / "overrides.yaml"
    if overrides_file.is_file():
        loaded = OmegaConf.to_container(OmegaConf.load(overrides_file))
        if not isinstance(loaded, list):
            raise InputError(f"{overrides_file} should hold a list of override strings")
        overrides = parse_overrides([str(x) for x in loaded])
    config_file = hydra_dir / "config.yaml"
    if config_file.is_file():
        cfg = OmegaConf.load(config_file)
        value = OmegaConf.select(cfg, "validator.margin_m", default=None)
        if value is not None:
            margin = float(value)
        comparisons = comparisons_of(cfg, str(config_file))
    return overrides, margin, comparisons


def load_sweep(sweep_dir: Path) -> list[Variant]:
    """The variants of a sweep (or of one run directory), jobs in job-number order."""
    sweep_dir = Path(sweep_dir)
    if sweep_dir.exists() and not sweep_dir.is_dir():
        raise InputError(
            f"{sweep_dir} is a file, not a sweep directory: give the directory `retarget -m` "
            "wrote (hydra.sweep.dir, default multirun/<date>/<time>) or one run's directory"
        )
    if not sweep_dir.is_dir():
        raise InputError(f"sweep directory {sweep_dir} does not exist")
    jobs = _job_dirs(sweep_dir)
    if not jobs:
        raise InputError(
            f"{sweep_dir} holds no finished job: expected <job>/summary.json (a `retarget -m` "
            "sweep directory) or summary.json (one run); unfinished jobs have an INCOMPLETE file"
        )
    variants: dict[tuple[tuple[str, str], ...], Variant] = {}
    for job in jobs:
        overrides, margin, comparisons = _job_config(job)
        variant_keys = {k: v for k, v in overrides.items() if k not in SEQUENCE_KEYS}
        key = tuple(sorted(variant_keys.items()))
        variant = variants.setdefault(key, Variant(overrides=variant_keys, margin_m=margin))
        variant.comparisons += [c for c in comparisons if c not in variant.comparisons]
        variant.jobs.append(job)
        summary = _load_json(job / "summary.json")
        sequences = summary.get("sequences") if isinstance(summary, dict) else None
        if not isinstance(sequences, dict):
            raise InputError(f"{job / 'summary.json'} has no 'sequences' object")
        directories = summary.get("directories")
        for name, metrics in sequences.items():
            if name in variant.sequences:
                variant.notes.append(
                    f"sequence {name!r} ran twice for {variant.label(variant_keys)}; "
                    f"kept {variant.sequence_dirs[name].parent}, ignored {job}"
                )
                continue
            variant.sequences[name] = metrics
            variant.sequence_dirs[name] = job / _sequence_folder(name, directories)
    return list(variants.values())


def swept_keys(variants: Sequence[Variant]) -> list[str]:
    """Override keys whose value differs between variants, in first-seen order."""
    keys: list[str] = []
    for v in variants:
        keys.extend(k for k in v.overrides if k not in keys)
    return [k for k in keys if len({v.overrides.get(k) for v in variants}) > 1]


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
