"""The always-on sinks: trajectory files, ``metrics.json`` and ``report.md``.

They are not a config group: every run writes these files (DESIGN, "Outputs"), so the
engine takes them from :func:`default_sinks`. Every file is written atomically through
:mod:`retarget_framework.io`.

``metrics.json`` writes an undefined metric (NaN in memory) as ``null``, the reason in
``report.md`` (DESIGN, amendments): Python's bare ``NaN`` literal is not JSON, and
strict parsers (``JSON.parse``, ``jq``) reject the whole file.
:func:`retarget_framework.io.loads_json` reads ``null`` back as NaN.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from retarget_framework.io import (
    OutputError,
    atomic_save_npz,
    atomic_write_json,
    atomic_write_text,
)
from retarget_framework.stages.sink import RunContext, SequenceResult, Sink
from retarget_framework.types import RobotTrajectory

TRAJECTORY_NPZ = "trajectory.npz"
TRAJECTORY_CSV = "trajectory.csv"
METRICS_JSON = "metrics.json"
REPORT_MD = "report.md"
# Files other sinks may write beside the report, linked from it when present.
VIEWABLE_FILES: dict[str, str] = {
    "recording.rrd": "rerun recording (open with `rerun recording.rrd`)",
    "side_by_side.mp4": "source and robot side by side",
}
CSV_FORMAT = "%.9g"  # 9 significant digits: 1e-9 relative, far below any joint's precision

# Report sections, in this order; other prefixes follow alphabetically, undotted keys last.
METRIC_GROUPS: dict[str, str] = {
    "reconstruction": "Reconstruction",
    "retarget": "Retargeting fidelity",
    "temporal": "Temporal regularity",
    "validation": "Validation",
    "timing": "Timing",
    "hands": "Hands",
    "truth": "Against ground truth",
}
SEQUENCE_GROUP = "Sequence"


def _sequence_dir(context: RunContext) -> Path:
    try:
        context.sequence_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(
            f"cannot create the sequence directory {context.sequence_dir}: {exc}"
        ) from exc
    return context.sequence_dir


class TrajectorySink(Sink):
    """``trajectory.npz`` and ``trajectory.csv`` of the final trajectory.

    npz keys: ``q`` (T, C) float64 [rad], ``names`` (C,) unicode, ``fps`` () [frames/s],
    ``t`` (T,) [s], ``residual`` (T,) [cost], and ``hand_states`` (2, T) unicode when the
    hand adapter produced states. No object arrays: ``np.load(allow_pickle=False)`` works.
    The CSV has a header ``t,<name>,...`` and one row per frame.
    """

    def write(self, result: SequenceResult, context: RunContext) -> list[Path]:
        directory = _sequence_dir(context)
        trajectory = result.trajectory
        return [
            self.write_npz(trajectory, directory / TRAJECTORY_NPZ),
            self.write_csv(trajectory, directory / TRAJECTORY_CSV),
        ]

    @staticmethod
    def write_npz(trajectory: RobotTrajectory, path: Path) -> Path:
        arrays: dict[str, Any] = {
            "q": np.asarray(trajectory.q, dtype=np.float64),
            "names": np.array(trajectory.names, dtype=np.str_).reshape(len(trajectory.names)),
            "fps": np.float64(trajectory.fps),
            "t": np.asarray(trajectory.t, dtype=np.float64),
            "residual": np.asarray(trajectory.residual, dtype=np.float64),
        }
        if trajectory.hand_states is not None:
            arrays["hand_states"] = np.array(
                [list(side) for side in trajectory.hand_states], dtype=np.str_
            ).reshape(2, -1)
        return atomic_save_npz(path, **arrays)

    @staticmethod
    def write_csv(trajectory: RobotTrajectory, path: Path) -> Path:
        text = io.StringIO()
        csv.writer(text, lineterminator="\n").writerow(["t", *trajectory.names])
        table = np.column_stack([trajectory.t, trajectory.q]) if trajectory.frames else None
        if table is not None:
            np.savetxt(text, table, fmt=CSV_FORMAT, delimiter=",")
        return atomic_write_text(path, text.getvalue())


def _json_value(key: str, value: Any) -> float | int | str | bool:
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bool | int | float | str):
        return value
    raise OutputError(
        f"metric {key!r} is a {type(value).__name__} ({value!r}); metrics must be numbers "
        "or strings"
    )


class MetricsSink(Sink):
    """``metrics.json``: ``result.metrics`` as a flat object (``null`` where undefined)."""

    publishes_metrics = True

    def write(self, result: SequenceResult, context: RunContext) -> list[Path]:
        path = _sequence_dir(context) / METRICS_JSON
        metrics = {key: _json_value(key, value) for key, value in result.metrics.items()}
        return [atomic_write_json(path, metrics)]


def _cell(value: Any) -> str:
    """Markdown table cell: numbers to 6 significant digits, pipes escaped."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bool | int):
        text = str(value)
    elif isinstance(value, float):
        text = "NaN" if math.isnan(value) else f"{value:.6g}"
    else:
        text = str(value)
    return text.replace("|", "\\|").replace("\n", " ")


def _table(header: Iterable[str], rows: Iterable[Iterable[Any]]) -> list[str]:
    header = list(header)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return [*lines, ""]


def _flatten(settings: Mapping[str, Any], prefix: str = "") -> Iterable[tuple[str, Any]]:
    for key, value in settings.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            yield from _flatten(value, f"{name}.")
        elif str(key) != "_target_":  # the stage table already names each class
            yield name, value


def _is_nan(value: Any) -> bool:
    return isinstance(value, float | np.floating) and math.isnan(float(value))


def _group_metrics(metrics: Mapping[str, Any]) -> dict[str, list[str]]:
    groups: dict[str, list[str]] = {}
    for key in metrics:
        prefix = key.split(".", 1)[0] if "." in key else ""
        groups.setdefault(prefix, []).append(key)
    known = [p for p in METRIC_GROUPS if p in groups]
    others = sorted(p for p in groups if p not in METRIC_GROUPS and p)
    ordered = {p: groups[p] for p in [*known, *others]}
    if "" in groups:
        ordered[""] = groups[""]
    return ordered


class ReportSink(Sink):
    """``report.md``: what ran, the metrics as tables, every warning.

    A NaN metric carries the reason it is undefined from ``result.nan_reasons``; one
    without a recorded reason is listed under the warnings, so the omission is visible.
    """

    publishes_metrics = True

    def write(self, result: SequenceResult, context: RunContext) -> list[Path]:
        path = _sequence_dir(context) / REPORT_MD
        return [atomic_write_text(path, self.render(result, context))]

    def render(self, result: SequenceResult, context: RunContext) -> str:
        return "\n".join(
            [
                *self._header(result),
                *self._what_ran(result, context),
                *self._metrics(result),
                *self._figures(context),
                *self._warnings(result),
            ]
        )

    @staticmethod
    def _figures(context: RunContext) -> list[str]:
        """Embed the PNG plots and link the recording/video that earlier sinks wrote.

        The files are found in the sequence directory rather than named here, so the
        report embeds whatever the configured plot sinks produced (a run directory is
        never reused, so no file is stale).
        """
        directory = context.sequence_dir
        if not directory.is_dir():
            return []
        pngs = sorted(directory.glob("*.png"))
        media = [directory / name for name in VIEWABLE_FILES if (directory / name).is_file()]
        if not pngs and not media:
            return []
        lines = ["## Plots", ""]
        for png in pngs:
            lines += [f"![{png.stem.replace('_', ' ')}]({png.name})", ""]
        if media:
            lines += [
                f"- [{path.name}]({path.name}): {VIEWABLE_FILES[path.name]}" for path in media
            ]
            lines.append("")
        return lines

    @staticmethod
    def _header(result: SequenceResult) -> list[str]:
        before, after = result.trajectory_before_filter, result.trajectory
        obs = result.observations
        sources = ", ".join(obs.sources) if obs.sources else "(not recorded)"
        return [
            f"# Retargeting report: {result.trajectory.sequence}",
            "",
            f"- input: {obs.frames} frames at {obs.fps:g} frames/s from {sources}",
            f"- robot: {result.robot.description.name} ({len(after.names)} commands)",
            f"- trajectory: {before.frames} frames at {before.fps:g} frames/s before the "
            f"filters, {after.frames} frames at {after.fps:g} frames/s after",
            *(f"- {line}" for line in result.targets.info),
            "",
        ]

    @staticmethod
    def _what_ran(result: SequenceResult, context: RunContext) -> list[str]:
        lines = ["## What ran", ""]
        lines += _table(["stage", "plugin"], context.stages.items())
        settings = list(_flatten(context.settings))
        if settings:
            lines += ["### Settings", ""]
            lines += _table(["setting", "value"], settings)
        return lines

    @staticmethod
    def _self_report_vs_truth(metrics: Mapping[str, Any]) -> list[str]:
        """The self-reported geometry errors beside the same errors against the truth."""
        stems = ("upper_arm_deg", "forearm_deg", "elbow_bend_dir_deg", "palm_deg")
        if not any(f"truth.{stem}_mean" in metrics for stem in stems):
            return []
        rows = []
        for stem in stems:
            cells = []
            for prefix in ("retarget", "truth", "truth.camera"):
                mean, p95 = (metrics.get(f"{prefix}.{stem}_{stat}") for stat in ("mean", "p95"))
                cells.append("–" if mean is None else f"{_cell(mean)} / {_cell(p95)}")
            rows.append((stem.removesuffix("_deg").replace("_", " "), *cells))
        return [
            "### Self-report and truth [°, mean / P95]",
            "",
            "`retarget.*` compare the robot with this run's reconstruction; `truth.*` with the "
            "true motion in the true torso frame, `truth.camera.*` in camera axes.",
            "",
            *_table(["error", "retarget (self-report)", "truth (torso)", "truth (camera)"], rows),
        ]

    @staticmethod
    def _metrics(result: SequenceResult) -> list[str]:
        metrics = result.metrics
        lines = ["## Metrics", ""]
        if not metrics:
            return [*lines, "No metrics were computed.", ""]
        lines += ReportSink._self_report_vs_truth(metrics)
        for prefix, keys in _group_metrics(metrics).items():
            title = METRIC_GROUPS.get(prefix, prefix.capitalize() or SEQUENCE_GROUP)
            rows = []
            for key in keys:
                value = metrics[key]
                why = ""
                if _is_nan(value):
                    why = "undefined: " + result.nan_reasons.get(key, "no reason recorded")
                rows.append((key, value, why))
            lines += [f"### {title}", ""]
            lines += _table(["metric", "value", "note"], rows)
        return lines

    @staticmethod
    def _warnings(result: SequenceResult) -> list[str]:
        # Each warning once, under the stage that raised it: notes travel downstream (a
        # reconstructor keeps the observer's notes, the run's warnings gather the stages'
        # notes), so a later list repeats what an earlier one said.
        items: list[tuple[str, str]] = []
        seen: set[str] = set()
        for source, notes in (
            ("observations", result.observations.notes),
            ("reconstruction", result.motion.notes),
            ("targets", result.targets.notes),
            ("hands", result.hands.notes),
            ("run", tuple(result.warnings)),
        ):
            for note in notes:
                if note not in seen:
                    seen.add(note)
                    items.append((source, note))
        converged = np.asarray(result.ik.converged, dtype=bool)
        if converged.size and not converged.all():
            frames = np.flatnonzero(~converged)
            shown = ", ".join(str(int(f)) for f in frames[:20])
            more = f" and {frames.size - 20} more" if frames.size > 20 else ""
            items.append(
                (
                    "ik",
                    f"the solver did not converge on {frames.size} of {converged.size} "
                    f"frames: {shown}{more}",
                )
            )
        missing = [
            k for k, v in result.metrics.items() if _is_nan(v) and k not in result.nan_reasons
        ]
        if missing:
            items.append(("report", "NaN metrics without a recorded reason: " + ", ".join(missing)))
        lines = ["## Warnings", ""]
        if not items:
            return [*lines, "None.", ""]
        return [*lines, *(f"- **{source}**: {text}" for source, text in items), ""]


def default_sinks() -> list[Sink]:
    """The sinks every run writes, in order: trajectory files, metrics, report."""
    return [TrajectorySink(), MetricsSink(), ReportSink()]
