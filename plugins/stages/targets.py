"""Target extractors: ``relative_geometry`` (the paper, section V) and ``absolute_position``
(the baseline that transfers scaled elbow and wrist positions)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from retarget_framework.errors import ConfigError
from retarget_framework.geometry import (
    active_arms,
    arm_geometry,
    blended_bend,
    camera_to_robot,
    image_bilateral_relation,
    palm_targets,
    raised_arms,
)
from retarget_framework.plugins import ConfigEntry
from retarget_framework.robot import RobotKinematics
from retarget_framework.stages.target_extractor import TargetExtractor
from retarget_framework.types import GeometricTargets, HumanMotion


@dataclass
class RelativeGeometryConfig:
    """Attributes:
    calibration_frame: t0 of eq. (11); the person should be in the robot's reference
        posture there (arms relaxed at the sides), as the demo sequences are at frame 0.
    palm_calibration: use eq. (11); ``false`` targets the human palm frame as is.
    bilateral: emit the wrist relations (stage 2 of the IK runs on them).
    height_bound: |r_y| is clipped to this many shoulder widths before optimisation.
    bend_full_weight_deg: flexion at which the bending direction gets full weight.
    bend_zero_weight_deg: flexion up to which it gets none (a resting arm's elbow).
    active_threshold_deg: an arm whose forearm leaves the hanging direction by more than
        this anywhere in the sequence is active.
    """

    _target_: str = "retarget_plugins.stages.targets.RelativeGeometry"
    calibration_frame: int = 0
    palm_calibration: bool = True
    bilateral: bool = True
    height_bound: float = 1.0
    bend_full_weight_deg: float = 30.0
    bend_zero_weight_deg: float = 15.0
    active_threshold_deg: float = 30.0


@dataclass
class AbsolutePositionConfig:
    """Attributes: as :class:`RelativeGeometryConfig`; positions are scaled per arm by the
    ratio of robot to human arm length about each shoulder."""

    _target_: str = "retarget_plugins.stages.targets.AbsolutePosition"
    calibration_frame: int = 0
    palm_calibration: bool = True
    active_threshold_deg: float = 30.0


def _arm_joints_robot(
    motion: HumanMotion, calibration_frame: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Shoulders, elbows, wrists (T, H, 3) in robot-aligned axes, after checking that the
    calibration frame lies in the sequence."""
    _check_frame(motion, calibration_frame)
    return (
        camera_to_robot(motion.shoulders),
        camera_to_robot(motion.elbows),
        camera_to_robot(motion.wrists),
    )


def _check_frame(motion: HumanMotion, frame: int) -> None:
    if not 0 <= frame < motion.frames:
        raise ConfigError(
            f"targets.calibration_frame={frame} is outside sequence {motion.sequence!r} "
            f"(valid: 0..{motion.frames - 1})"
        )


class RelativeGeometry(TargetExtractor):
    def __init__(
        self,
        calibration_frame: int = 0,
        palm_calibration: bool = True,
        bilateral: bool = True,
        height_bound: float = 1.0,
        bend_full_weight_deg: float = 30.0,
        bend_zero_weight_deg: float = 15.0,
        active_threshold_deg: float = 30.0,
    ) -> None:
        if height_bound <= 0:
            raise ConfigError(f"targets.height_bound must be > 0, got {height_bound}")
        if not 0 < bend_full_weight_deg <= 90:
            raise ConfigError(
                f"targets.bend_full_weight_deg must be in (0, 90], got {bend_full_weight_deg}"
            )
        self.calibration_frame = calibration_frame
        self.palm_calibration = palm_calibration
        self.bilateral = bilateral
        self.height_bound = height_bound
        if not 0 <= bend_zero_weight_deg < bend_full_weight_deg:
            raise ConfigError(
                "targets.bend_zero_weight_deg must be in [0, bend_full_weight_deg), got "
                f"{bend_zero_weight_deg}"
            )
        self.bend_full_weight_deg = bend_full_weight_deg
        self.bend_zero_weight_deg = bend_zero_weight_deg
        self.active_threshold_deg = active_threshold_deg

    def extract(self, motion: HumanMotion, robot: RobotKinematics) -> GeometricTargets:
        shoulder, elbow, wrist = _arm_joints_robot(motion, self.calibration_frame)
        arm = arm_geometry(
            shoulder,
            elbow,
            wrist,
            full_weight_deg=self.bend_full_weight_deg,
            zero_weight_deg=self.bend_zero_weight_deg,
        )
        active = active_arms(arm.forearm, motion.valid, self.active_threshold_deg)
        palm = palm_targets(
            motion.hands,
            robot.reference_features.palm_rotation,
            self.calibration_frame if self.palm_calibration else None,
        )
        relation = weight = None
        if self.bilateral:
            # The human relation from the image, as eq. (7) defines it (see
            # image_bilateral_relation); the robot's is matched in its frontal plane.
            relation = image_bilateral_relation(
                motion.shoulders, motion.wrists, height_bound=self.height_bound
            ).relation
            raised = raised_arms(arm.forearm, self.active_threshold_deg).all(axis=1)
            weight = (active.all(axis=1) & raised & motion.valid).astype(np.float64)
        return GeometricTargets(
            sequence=motion.sequence,
            fps=motion.fps,
            active=active,
            palm_rotation_robot=palm,
            upper_arm_dir_robot=arm.upper_arm,
            forearm_dir_robot=arm.forearm,
            elbow_flexion_rad=arm.flexion_rad,
            elbow_bend_dir_robot=blended_bend(arm),
            elbow_bend_weight=np.ones_like(arm.bend_weight),
            wrist_relation=relation,
            bilateral_weight=weight,
            palm_weight=motion.hand_valid.astype(np.float64),
        )

    def __repr__(self) -> str:
        return (
            f"RelativeGeometry(calibration_frame={self.calibration_frame}, "
            f"palm_calibration={self.palm_calibration}, bilateral={self.bilateral}, "
            f"height_bound={self.height_bound})"
        )


class AbsolutePosition(TargetExtractor):
    def __init__(
        self,
        calibration_frame: int = 0,
        palm_calibration: bool = True,
        active_threshold_deg: float = 30.0,
    ) -> None:
        self.calibration_frame = calibration_frame
        self.palm_calibration = palm_calibration
        self.active_threshold_deg = active_threshold_deg

    def extract(self, motion: HumanMotion, robot: RobotKinematics) -> GeometricTargets:
        shoulder, elbow, wrist = _arm_joints_robot(motion, self.calibration_frame)
        arm = arm_geometry(shoulder, elbow, wrist)
        active = active_arms(arm.forearm, motion.valid, self.active_threshold_deg)
        ref = robot.reference_features
        robot_len = np.linalg.norm(ref.elbow - ref.shoulder, axis=-1) + np.linalg.norm(
            ref.wrist - ref.elbow, axis=-1
        )  # (H,)
        valid = motion.valid
        human_len = np.median(
            np.linalg.norm(elbow - shoulder, axis=-1)[valid]
            + np.linalg.norm(wrist - elbow, axis=-1)[valid],
            axis=0,
        )  # (H,)
        scale = (robot_len / np.maximum(human_len, 1e-6))[None, :, None]
        elbow_target = ref.shoulder[None] + scale * (elbow - shoulder)
        wrist_target = ref.shoulder[None] + scale * (wrist - shoulder)
        palm = palm_targets(
            motion.hands,
            ref.palm_rotation,
            self.calibration_frame if self.palm_calibration else None,
        )
        return GeometricTargets(
            sequence=motion.sequence,
            fps=motion.fps,
            active=active,
            palm_rotation_robot=palm,
            elbow_position_robot=elbow_target,
            wrist_position_robot=wrist_target,
            palm_weight=motion.hand_valid.astype(np.float64),
        )

    def __repr__(self) -> str:
        return (
            f"AbsolutePosition(calibration_frame={self.calibration_frame}, "
            f"palm_calibration={self.palm_calibration})"
        )


def config_entries() -> list[ConfigEntry]:
    return [
        ConfigEntry(
            "targets",
            "relative_geometry",
            RelativeGeometryConfig,
            "arm directions, elbow, calibrated palm and bilateral relations (the paper)",
        ),
        ConfigEntry(
            "targets",
            "absolute_position",
            AbsolutePositionConfig,
            "scaled elbow and wrist positions (baseline)",
        ),
    ]
