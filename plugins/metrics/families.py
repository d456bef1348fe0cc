"""The built-in metric families: each wraps the core's metric functions
(``retarget_framework.metrics*``, also behind :func:`retarget_framework.api.score`) over a
finished :class:`~retarget_framework.stages.SequenceResult`.

Fidelity and the task are measured on the conditioned commands on the motion's frames
(``result.at_motion``: for a retimed trajectory, the path it follows); the temporal
statistics on the commands in their own timing (``result.timed``) against the commands
the filter received (``result.trajectory_before_filter``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, make_dataclass
from typing import Any

from retarget_framework.metrics import retarget_errors, retarget_metrics, truth_retarget_metrics
from retarget_framework.metrics_hands import hand_metrics
from retarget_framework.metrics_reconstruction import reconstruction_metrics, truth_metrics
from retarget_framework.metrics_task import task_metrics
from retarget_framework.metrics_temporal import temporal_metrics, temporal_nan_reasons
from retarget_framework.plugins import ConfigEntry
from retarget_framework.stages.metric import Measurement, Metric
from retarget_framework.stages.sink import SequenceResult
from retarget_plugins.repair.roundtrip import (
    OUTLIERS_AFTER,
    OUTLIERS_BEFORE,
    DetectorConfig,
    detect,
    detector_config,
)


class RetargetFamily(Metric):
    """``retarget.*``: the robot's arm geometry against the targets (Table II), with the
    per-frame series behind them."""

    def measure(self, result: SequenceResult) -> Measurement:
        robot = result.robot
        q_arms = result.at_motion.q[:, : robot.arm_dof]
        errors = retarget_errors(result.motion, q_arms, robot, result.targets)
        values, reasons = retarget_metrics(errors, result.targets.active, result.motion.valid)
        series = {
            "retarget.upper_arm_deg": errors.upper_arm_deg,
            "retarget.forearm_deg": errors.forearm_deg,
            "retarget.elbow_bend_dir_deg": errors.bend_deg,
            "retarget.elbow_flexion_deg": errors.flexion_deg,
            "retarget.palm_deg": errors.palm_deg,
            "retarget.relation_human": errors.relation_human,
            "retarget.relation_robot": errors.relation_robot,
        }
        return Measurement(values, reasons, series)


class TruthRetargetFamily(Metric):
    """``truth.*`` of the robot: its arm geometry against the ground truth (demo, mocap)."""

    def measure(self, result: SequenceResult) -> Measurement:
        robot = result.robot
        q_arms = result.at_motion.q[:, : robot.arm_dof]
        return Measurement(
            *truth_retarget_metrics(
                result.observations.truth, result.motion, q_arms, robot, result.targets
            )
        )


class TaskFamily(Metric):
    """``task.*``: reach-to-grasp outcomes of the commands in the robot's workspace."""

    def measure(self, result: SequenceResult) -> Measurement:
        trajectory = result.at_motion
        q_arms = trajectory.q[:, : result.robot.arm_dof]
        return Measurement(
            *task_metrics(result.observations.truth, q_arms, result.robot, trajectory.fps)
        )


class TemporalFamily(Metric):
    """``temporal.*``: Table III's step statistics of the arm commands before and after
    conditioning."""

    def measure(self, result: SequenceResult) -> Measurement:
        before, after = result.trajectory_before_filter, result.timed
        arm_dof = result.robot.arm_dof
        return Measurement(
            temporal_metrics(before.q, after.q, slice(0, arm_dof)),
            temporal_nan_reasons(before.frames, after.frames, arm_dof),
        )


class HandsFamily(Metric):
    """``hands.*``: hand states against the truth, switching rates, and how often the
    clearance stage changed a frame."""

    def measure(self, result: SequenceResult) -> Measurement:
        clearance = result.clearance
        adjusted = int(clearance.adjusted.sum()) if clearance is not None else None
        infeasible = (
            int(clearance.infeasible.sum())
            if clearance is not None and clearance.infeasible is not None
            else None
        )
        return Measurement(
            *hand_metrics(
                result.hands, result.observations.truth, result.motion.fps, adjusted, infeasible
            )
        )


class ReconstructionFamily(Metric):
    """``reconstruction.*``: the motion against the observations (2D reprojection, local 3D
    residuals, hand accelerations)."""

    def measure(self, result: SequenceResult) -> Measurement:
        return Measurement(*reconstruction_metrics(result.motion, result.observations))


class TruthReconstructionFamily(Metric):
    """``truth.*`` of the reconstruction: the motion against the ground truth."""

    def measure(self, result: SequenceResult) -> Measurement:
        return Measurement(*truth_metrics(result.motion, result.observations.truth))


class RoundTripFamily(Metric):
    """``reconstruction.roundtrip_outliers_before/after``: round-trip hand outliers in the
    reconstruction and in the motion the robot follows (after the repair), by one detector
    whichever repairer ran, so the counts compare across ``repair=`` options."""

    def __init__(self, detector: Any = None) -> None:
        self.detector = detector_config(detector, "metrics.roundtrip.detector")

    def measure(self, result: SequenceResult) -> Measurement:
        reconstructed = result.motion_before_repair
        if reconstructed is None:
            reconstructed = result.motion
        before = int(detect(reconstructed, self.detector).sum())
        after = (
            before
            if result.motion is reconstructed
            else int(detect(result.motion, self.detector).sum())
        )
        return Measurement({OUTLIERS_BEFORE: before, OUTLIERS_AFTER: after})


def _config(cls: type[Metric]) -> type:
    """A family's config node: its class, no options."""
    target = f"{cls.__module__}.{cls.__qualname__}"
    return make_dataclass(f"{cls.__name__}Config", [("_target_", str, field(default=target))])


@dataclass
class RoundTripFamilyConfig:
    """``metrics.roundtrip``: the detector's thresholds (those of ``repair.detector``)."""

    _target_: str = f"{__name__}.RoundTripFamily"
    detector: DetectorConfig = field(default_factory=DetectorConfig)


def config_entries() -> list[ConfigEntry]:
    families: list[tuple[str, type, str]] = [
        ("retarget", _config(RetargetFamily), "retarget.*: arm geometry against the targets"),
        ("truth_retarget", _config(TruthRetargetFamily), "truth.*: the robot against the truth"),
        ("task", _config(TaskFamily), "task.*: reach-to-grasp outcomes in the robot's workspace"),
        ("temporal", _config(TemporalFamily), "temporal.*: joint-step statistics (Table III)"),
        ("hands", _config(HandsFamily), "hands.*: hand states, switching, clearance edits"),
        (
            "reconstruction",
            _config(ReconstructionFamily),
            "reconstruction.*: the motion against the observations",
        ),
        (
            "truth_reconstruction",
            _config(TruthReconstructionFamily),
            "truth.*: the reconstruction against the truth",
        ),
        (
            "roundtrip",
            RoundTripFamilyConfig,
            "round-trip hand outliers before and after the repair",
        ),
    ]
    return [ConfigEntry("metric", name, node, text) for name, node, text in families]
