"""Target extractors: ``relative_geometry`` (the paper, section V) and ``absolute_position``
(the baseline that transfers scaled elbow and wrist positions)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from retarget_framework.calibration import (
    AUTO,
    ArmDirections,
    PalmCalibration,
    calibrate,
    check_calibration_frame,
    reference_arm,
)
from retarget_framework.errors import ConfigError
from retarget_framework.frames import (
    TargetFrame,
    apply,
    apply_rotations,
    check_frame,
    human_bilateral_relation,
    target_frame,
)
from retarget_framework.geometry import (
    active_arms,
    arm_geometry,
    blended_bend,
    palm_frames,
    raised_arms,
)
from retarget_framework.plugins import ConfigEntry
from retarget_framework.ranges import Range, at_least, between, greater, ranges
from retarget_framework.robot import RobotKinematics
from retarget_framework.rotations import bridge_rotation_gaps
from retarget_framework.stages.target_extractor import TargetExtractor
from retarget_framework.types import FloatArray, GeometricTargets, HumanMotion
from retarget_plugins.repair.roundtrip import motion_confidence

TORSO_SMOOTHING_FRAMES = 2.0  # σ [frames] of the torso frame's smoothing (as the root's)
PALM_BRIDGE_FRAMES = 8  # longest unseen-hand gap a palm target is interpolated across


@ranges(
    torso_smoothing_frames=at_least(0.0, "sigma [frames]; 0 = none"),
    height_bound=greater(0.0, "[shoulder widths]"),
    bend_full_weight_deg=Range(0.0, 90.0, low_open=True, reason="[deg]"),
    bend_zero_weight_deg=between(0.0, 90.0, "[deg], below bend_full_weight_deg"),
    active_threshold_deg=between(0.0, 180.0, "[deg]"),
    palm_bridge_frames=at_least(0, "[frames]"),
)
@dataclass
class RelativeGeometryConfig:
    """Attributes:
    frame: ``torso`` (targets in the person's torso frame, placed on the robot's torso)
        or ``camera`` (the paper's camera axes; see :mod:`retarget_framework.frames`).
    torso_smoothing_frames: σ [frames] of the Gaussian smoothing the torso frame.
    calibration_frame: t0 of eq. (11): ``auto`` (frames chosen from evidence and
        combined, :mod:`retarget_framework.calibration`) or a frame index, where the
        person must be in the robot's reference posture (arms relaxed at the sides).
    palm_calibration: use eq. (11); ``false`` targets the human palm frame as is.
    bilateral: emit the wrist relations (stage 2 of the IK runs on them).
    height_bound: |r_y| is clipped to this many shoulder widths before optimisation.
    bend_full_weight_deg: flexion at which the bending direction gets full weight.
    bend_zero_weight_deg: flexion up to which it gets none (a resting arm's elbow).
    active_threshold_deg: an arm whose forearm leaves the hanging direction by more than
        this anywhere in the sequence is active.
    palm_bridge_frames: a hand unseen for at most this many frames between two seen ones
        keeps a palm target, interpolated between them (else the wrist would drop to its
        regularised pose for the gap and jump back).
    """

    _target_: str = "retarget_plugins.targets.geometry.RelativeGeometry"
    frame: str = "torso"
    torso_smoothing_frames: float = TORSO_SMOOTHING_FRAMES
    calibration_frame: Any = AUTO
    palm_calibration: bool = True
    bilateral: bool = True
    height_bound: float = 1.0
    bend_full_weight_deg: float = 30.0
    bend_zero_weight_deg: float = 15.0
    active_threshold_deg: float = 30.0
    palm_bridge_frames: int = PALM_BRIDGE_FRAMES


@ranges(
    torso_smoothing_frames=at_least(0.0, "sigma [frames]; 0 = none"),
    active_threshold_deg=between(0.0, 180.0, "[deg]"),
    palm_bridge_frames=at_least(0, "[frames]"),
)
@dataclass
class AbsolutePositionConfig:
    """Attributes: as :class:`RelativeGeometryConfig`; positions are scaled per arm by the
    ratio of robot to human arm length about each shoulder."""

    _target_: str = "retarget_plugins.targets.geometry.AbsolutePosition"
    frame: str = "torso"
    torso_smoothing_frames: float = TORSO_SMOOTHING_FRAMES
    calibration_frame: Any = AUTO
    palm_calibration: bool = True
    active_threshold_deg: float = 30.0
    palm_bridge_frames: int = PALM_BRIDGE_FRAMES


class _FrameAndPalm:
    """What both extractors share: the target frame and the palm calibration of eq. (11).

    The calibration is computed (and stored in the targets) even with
    ``palm_calibration=false``: it is the reference the palm metrics score against, so
    the ablation is measured against the same reference as the full method.
    """

    def __init__(
        self,
        frame: str,
        torso_smoothing_frames: float,
        calibration_frame: int | str,
        palm_calibration: bool,
        palm_bridge_frames: int = PALM_BRIDGE_FRAMES,
    ) -> None:
        self.frame = check_frame(frame)
        if (
            isinstance(palm_bridge_frames, bool)
            or int(palm_bridge_frames) != palm_bridge_frames
            or palm_bridge_frames < 0
        ):
            raise ConfigError(
                f"targets.palm_bridge_frames must be an integer >= 0, got {palm_bridge_frames!r}"
            )
        self.palm_bridge_frames = int(palm_bridge_frames)
        if not (np.isfinite(torso_smoothing_frames) and torso_smoothing_frames >= 0):
            raise ConfigError(
                "targets.torso_smoothing_frames must be >= 0 (0 = no smoothing), got "
                f"{torso_smoothing_frames}"
            )
        self.torso_smoothing_frames = float(torso_smoothing_frames)
        self.calibration_frame = check_calibration_frame(calibration_frame)
        self.palm_calibration = bool(palm_calibration)

    def _frame(self, motion: HumanMotion, robot: RobotKinematics) -> TargetFrame:
        return target_frame(
            motion.shoulders,
            motion.hips,
            robot.reference_features.shoulder,
            self.frame,
            smoothing_frames=self.torso_smoothing_frames,
        )

    def _palms(
        self,
        motion: HumanMotion,
        robot: RobotKinematics,
        frame: TargetFrame,
        upper_arm_robot: FloatArray,
        forearm_robot: FloatArray,
    ) -> tuple[FloatArray, PalmCalibration]:
        """Palm targets (T, H, 3, 3) in the robot base and the calibration behind them."""
        ref = robot.reference_features
        palms = apply_rotations(frame.camera_to_robot, palm_frames(motion.hands))
        calibration = calibrate(
            palms,
            ref.palm_rotation,
            self.calibration_frame,
            arm=ArmDirections(upper_arm_robot, forearm_robot),
            reference=reference_arm(robot),
            hand_confidence=np.where(motion.hand_valid, motion_confidence(motion), 0.0),
            valid=motion.valid,
            sequence=motion.sequence,
        )
        if self.palm_calibration:
            palms = calibration.rotation[None] @ palms
        return palms, calibration

    def _bridged_palms(
        self, palms: FloatArray, motion: HumanMotion
    ) -> tuple[FloatArray, FloatArray]:
        """Palm targets with short unseen gaps interpolated, and their (T, H) weights: 1
        where the hand is seen or bridged, 0 elsewhere (the wrist is then free)."""
        out = palms.copy()
        weight = np.zeros(motion.hand_valid.shape)
        for h in range(motion.hand_valid.shape[1]):
            out[:, h], filled = bridge_rotation_gaps(
                palms[:, h], motion.hand_valid[:, h], self.palm_bridge_frames
            )
            weight[:, h] = filled
        return out, weight

    def _settings(self) -> str:
        return (
            f"frame={self.frame!r}, calibration_frame={self.calibration_frame!r}, "
            f"palm_calibration={self.palm_calibration}, "
            f"palm_bridge_frames={self.palm_bridge_frames}"
        )


def _frame_fields(frame: TargetFrame, calibration: PalmCalibration) -> dict[str, Any]:
    return {
        "frame": frame.name,
        "camera_to_robot": frame.camera_to_robot,
        "palm_calibration_robot": calibration.rotation,
        "calibration_frames": calibration.frames,
        "calibration_arm_corrected": calibration.arm_corrected,
        "notes": (*frame.notes, *calibration.notes),
        "info": (frame.describe(), calibration.describe()),
    }


class RelativeGeometry(_FrameAndPalm, TargetExtractor):
    def __init__(
        self,
        frame: str = "torso",
        torso_smoothing_frames: float = TORSO_SMOOTHING_FRAMES,
        calibration_frame: int | str = AUTO,
        palm_calibration: bool = True,
        bilateral: bool = True,
        height_bound: float = 1.0,
        bend_full_weight_deg: float = 30.0,
        bend_zero_weight_deg: float = 15.0,
        active_threshold_deg: float = 30.0,
        palm_bridge_frames: int = PALM_BRIDGE_FRAMES,
    ) -> None:
        super().__init__(
            frame, torso_smoothing_frames, calibration_frame, palm_calibration, palm_bridge_frames
        )
        if height_bound <= 0:
            raise ConfigError(f"targets.height_bound must be > 0, got {height_bound}")
        if not 0 < bend_full_weight_deg <= 90:
            raise ConfigError(
                f"targets.bend_full_weight_deg must be in (0, 90], got {bend_full_weight_deg}"
            )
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
        frame = self._frame(motion, robot)
        A = frame.camera_to_robot
        arm = arm_geometry(
            apply(A, motion.shoulders),
            apply(A, motion.elbows),
            apply(A, motion.wrists),
            full_weight_deg=self.bend_full_weight_deg,
            zero_weight_deg=self.bend_zero_weight_deg,
        )
        active = active_arms(arm.forearm, motion.valid, self.active_threshold_deg)
        palm, calibration = self._palms(motion, robot, frame, arm.upper_arm, arm.forearm)
        palm, palm_weight = self._bridged_palms(palm, motion)
        relation = weight = None
        if self.bilateral:
            relation = human_bilateral_relation(
                motion.shoulders, motion.wrists, frame.name, A, height_bound=self.height_bound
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
            palm_weight=palm_weight,
            **_frame_fields(frame, calibration),
        )

    def __repr__(self) -> str:
        return (
            f"RelativeGeometry({self._settings()}, bilateral={self.bilateral}, "
            f"height_bound={self.height_bound})"
        )


class AbsolutePosition(_FrameAndPalm, TargetExtractor):
    def __init__(
        self,
        frame: str = "torso",
        torso_smoothing_frames: float = TORSO_SMOOTHING_FRAMES,
        calibration_frame: int | str = AUTO,
        palm_calibration: bool = True,
        active_threshold_deg: float = 30.0,
        palm_bridge_frames: int = PALM_BRIDGE_FRAMES,
    ) -> None:
        super().__init__(
            frame, torso_smoothing_frames, calibration_frame, palm_calibration, palm_bridge_frames
        )
        self.active_threshold_deg = active_threshold_deg

    def extract(self, motion: HumanMotion, robot: RobotKinematics) -> GeometricTargets:
        frame = self._frame(motion, robot)
        A = frame.camera_to_robot
        shoulder, elbow, wrist = (
            apply(A, x) for x in (motion.shoulders, motion.elbows, motion.wrists)
        )
        arm = arm_geometry(shoulder, elbow, wrist)
        active = active_arms(arm.forearm, motion.valid, self.active_threshold_deg)
        ref = robot.reference_features
        robot_len = np.linalg.norm(ref.elbow - ref.shoulder, axis=-1) + np.linalg.norm(
            ref.wrist - ref.elbow, axis=-1
        )  # (H,)
        # Arm lengths over the frames with a body (all frames when none has one: then no
        # arm is active and the positions are never used).
        valid = motion.valid if motion.valid.any() else np.ones_like(motion.valid)
        human_len = np.median(
            np.linalg.norm(elbow - shoulder, axis=-1)[valid]
            + np.linalg.norm(wrist - elbow, axis=-1)[valid],
            axis=0,
        )  # (H,)
        scale = (robot_len / np.maximum(human_len, 1e-6))[None, :, None]
        palm, calibration = self._palms(motion, robot, frame, arm.upper_arm, arm.forearm)
        palm, palm_weight = self._bridged_palms(palm, motion)
        return GeometricTargets(
            sequence=motion.sequence,
            fps=motion.fps,
            active=active,
            palm_rotation_robot=palm,
            elbow_position_robot=ref.shoulder[None] + scale * (elbow - shoulder),
            wrist_position_robot=ref.shoulder[None] + scale * (wrist - shoulder),
            palm_weight=palm_weight,
            **_frame_fields(frame, calibration),
        )

    def __repr__(self) -> str:
        return f"AbsolutePosition({self._settings()})"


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
