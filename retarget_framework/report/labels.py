"""What the report knows of metrics: labels, directions, defaults, and the comparisons the
experiment presets declare."""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from typing import Any

from retarget_framework.errors import InputError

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


def normalise_value(value: str) -> str:
    """An override's value as the report compares it (booleans and null in lower case)."""
    return value.lower() if value.lower() in ("true", "false", "null", "none") else value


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
                normalise_value(str(spec["baseline"])),
                normalise_value(str(spec["variant"])),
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
