"""Data passed between stages: frozen dataclasses that check their shapes on construction.

Axis names used in the shape annotations: ``T`` frames, ``K`` body keypoints
(:data:`BODY_KEYPOINTS`), ``H`` = 2 hands (index 0 = left, 1 = right: the person's
anatomical sides), ``21`` hand landmarks in OpenPose order, ``Q`` robot configuration
entries, ``C`` commands.

Units: metres, radians, pixels, seconds. Camera quantities use OpenCV axes (x right,
y down, z forward); ``*_robot`` quantities use robot-aligned axes (x forward, y left,
z up) reached through :data:`R_CAMERA_TO_ROBOT`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from retarget_framework.errors import InputError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

SIDES: tuple[str, str] = ("left", "right")
LEFT, RIGHT = 0, 1
N_HANDS = 2
# The named frames every arm of a robot description has (ArmSpec.<role>_frame).
FRAME_ROLES: tuple[str, str, str, str] = ("shoulder", "elbow", "wrist", "palm")
N_HAND_LANDMARKS = 21

# OpenPose hand order: wrist, then thumb/index/middle/ring/little, four points each.
HAND_WRIST = 0
HAND_THUMB = (1, 2, 3, 4)
HAND_INDEX = (5, 6, 7, 8)
HAND_MIDDLE = (9, 10, 11, 12)
HAND_RING = (13, 14, 15, 16)
HAND_LITTLE = (17, 18, 19, 20)
HAND_MCP = (5, 9, 13, 17)

# Canonical body keypoints every observer maps its own layout into; a source that
# lacks one gives it zero confidence (2D) or NaN (3D).
BODY_KEYPOINTS: tuple[str, ...] = (
    "nose",
    "neck",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
)
N_BODY = len(BODY_KEYPOINTS)

# Camera (x right, y down, z forward) -> robot (x forward, y left, z up): (x, y, z) -> (-z, x, -y)
# as the paper states. Rows are the robot axes expressed in camera coordinates.
R_CAMERA_TO_ROBOT: FloatArray = np.array(
    [[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]], dtype=np.float64
)


def _check(name: str, value: Any, shape: tuple[int | None, ...], *, owner: str) -> None:
    """Raise :class:`InputError` unless ``value`` is an ndarray of the given shape (None = any)."""
    if not isinstance(value, np.ndarray):
        raise InputError(f"{owner}.{name} must be a numpy array, got {type(value).__name__}")
    if value.ndim != len(shape) or any(
        s is not None and s != v for s, v in zip(shape, value.shape, strict=True)
    ):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise InputError(f"{owner}.{name} has shape {value.shape}, expected {want}")


def _check_optional(name: str, value: Any, shape: tuple[int | None, ...], *, owner: str) -> None:
    if value is not None:
        _check(name, value, shape, owner=owner)


@dataclass(frozen=True)
class GroundTruth:
    """What a synthetic source knows about its sequence (the demo observer)."""

    motion: HumanMotion
    hand_states: tuple[tuple[str, ...], tuple[str, ...]] | None = None  # per hand, per frame
    grasp_onset_frame: int | None = None
    object_position_camera: FloatArray | None = None  # (3,) [m]
    kind: str = "sign"  # "sign" or "grasp"


# The per-frame fields of Observations (first axis = frames).
OBSERVATION_FRAME_FIELDS = (
    "valid",
    "body_2d",
    "body_2d_conf",
    "hand_2d",
    "hand_2d_conf",
    "hand_local_3d",
    "hand_local_conf",
    "init_body_3d",
    "init_body_3d_conf",
    "init_hand_3d",
)


@dataclass(frozen=True)
class Observations:
    """Per-frame evidence from one or more perception sources, merged by frame index.

    Parts a source does not provide are ``None`` (absent), never zeros.
    """

    sequence: str
    fps: float  # [frames/s]
    image_size: tuple[int, int]  # (width, height) [px]
    intrinsics: FloatArray  # (3, 3) pinhole K [px]
    valid: BoolArray  # (T,) frame has a person
    sources: tuple[str, ...] = ()
    body_2d: FloatArray | None = None  # (T, K, 2) [px]
    body_2d_conf: FloatArray | None = None  # (T, K) in [0, 1]
    hand_2d: FloatArray | None = None  # (T, H, 21, 2) [px]
    hand_2d_conf: FloatArray | None = None  # (T, H, 21) in [0, 1]
    hand_local_3d: FloatArray | None = None  # (T, H, 21, 3) wrist-centred, camera axes [m]
    hand_local_conf: FloatArray | None = None  # (T, H) in [0, 1]
    init_body_3d: FloatArray | None = None  # (T, K, 3) frame-wise estimate, camera [m]
    # (T, K) in [0, 1]: how far init_body_3d is evidence of the 3D pose; None = all of it.
    # 0 where it is derived from the 2D keypoints and priors (a lift), a starting point only.
    init_body_3d_conf: FloatArray | None = None
    init_hand_3d: FloatArray | None = None  # (T, H, 21, 3) frame-wise estimate, camera [m]
    init_params: Mapping[str, FloatArray] = field(default_factory=dict)  # name -> (T, ...)
    truth: GroundTruth | None = None
    video_path: str | None = None  # the source video, for sinks that show its frames
    # The observations' image is the source video's turned counter-clockwise by this many
    # quarter turns (a rotated recording turned upright); a sink showing the video's
    # frames turns them alike.
    video_quarter_turns: int = 0
    notes: tuple[str, ...] = ()  # warnings for the report

    @property
    def frames(self) -> int:
        return int(self.valid.shape[0])

    def frames_slice(self, start: int, stop: int) -> Observations:
        """Frames ``start:stop`` of every per-frame field (:data:`OBSERVATION_FRAME_FIELDS`
        and ``init_params``). The ground truth is dropped: it covers the whole sequence."""
        cut: dict[str, Any] = {
            name: None if getattr(self, name) is None else getattr(self, name)[start:stop]
            for name in OBSERVATION_FRAME_FIELDS
        }
        params = {k: v[start:stop] for k, v in self.init_params.items()}
        return replace(self, truth=None, init_params=params, **cut)

    def __post_init__(self) -> None:
        owner = f"Observations[{self.sequence}]"
        _check("valid", self.valid, (None,), owner=owner)
        T = self.valid.shape[0]
        _check("intrinsics", self.intrinsics, (3, 3), owner=owner)
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise InputError(f"{owner}.fps must be a positive number, got {self.fps}")
        w, h = self.image_size
        if w <= 0 or h <= 0:
            raise InputError(f"{owner}.image_size must be positive (width, height), got {w}x{h}")
        _check_optional("body_2d", self.body_2d, (T, N_BODY, 2), owner=owner)
        _check_optional("body_2d_conf", self.body_2d_conf, (T, N_BODY), owner=owner)
        _check_optional("hand_2d", self.hand_2d, (T, N_HANDS, N_HAND_LANDMARKS, 2), owner=owner)
        _check_optional(
            "hand_2d_conf", self.hand_2d_conf, (T, N_HANDS, N_HAND_LANDMARKS), owner=owner
        )
        _check_optional(
            "hand_local_3d", self.hand_local_3d, (T, N_HANDS, N_HAND_LANDMARKS, 3), owner=owner
        )
        _check_optional("hand_local_conf", self.hand_local_conf, (T, N_HANDS), owner=owner)
        _check_optional("init_body_3d", self.init_body_3d, (T, N_BODY, 3), owner=owner)
        _check_optional("init_body_3d_conf", self.init_body_3d_conf, (T, N_BODY), owner=owner)
        _check_optional(
            "init_hand_3d", self.init_hand_3d, (T, N_HANDS, N_HAND_LANDMARKS, 3), owner=owner
        )
        for name in ("body_2d_conf", "hand_2d_conf", "hand_local_conf", "init_body_3d_conf"):
            conf = getattr(self, name)
            if conf is not None and (
                not np.all(np.isfinite(conf)) or conf.min(initial=0) < 0 or conf.max(initial=0) > 1
            ):
                raise InputError(f"{owner}.{name} must hold finite confidences in [0, 1]")
        for key, value in self.init_params.items():
            if value.shape[:1] != (T,):
                raise InputError(
                    f"{owner}.init_params[{key!r}] has {value.shape[:1]} frames, expected {T}"
                )


@dataclass(frozen=True)
class HumanMotion:
    """Reconstructed upper-body and hand motion in camera coordinates [m]."""

    sequence: str
    fps: float  # [frames/s]
    shoulders: FloatArray  # (T, H, 3)
    elbows: FloatArray  # (T, H, 3)
    wrists: FloatArray  # (T, H, 3)
    hands: FloatArray  # (T, H, 21, 3); landmark 0 coincides with the wrist
    valid: BoolArray  # (T,) frame carries a trustworthy body estimate
    hand_valid: BoolArray  # (T, H) hand seen (or repaired) in this frame
    neck: FloatArray | None = None  # (T, 3)
    # (T, H, 3) hip joint centres where seen, NaN where not (cropped); None = no source
    # observes hips. They give the torso frame its spine (geometry.person_torso_frames).
    hips: FloatArray | None = None
    params: Mapping[str, FloatArray] = field(default_factory=dict)  # human-model params (T, ...)
    # The human model's sequence constants (HumanModel.state(), e.g. the rig's body shape):
    # with them, ``params`` reproduce the landmarks in any instance of the same model.
    model_state: Mapping[str, FloatArray] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    @property
    def frames(self) -> int:
        return int(self.valid.shape[0])

    def __post_init__(self) -> None:
        owner = f"HumanMotion[{self.sequence}]"
        _check("valid", self.valid, (None,), owner=owner)
        T = self.valid.shape[0]
        for name in ("shoulders", "elbows", "wrists"):
            _check(name, getattr(self, name), (T, N_HANDS, 3), owner=owner)
        _check("hands", self.hands, (T, N_HANDS, N_HAND_LANDMARKS, 3), owner=owner)
        _check("hand_valid", self.hand_valid, (T, N_HANDS), owner=owner)
        _check_optional("neck", self.neck, (T, 3), owner=owner)
        _check_optional("hips", self.hips, (T, N_HANDS, 3), owner=owner)
        for name in ("shoulders", "elbows", "wrists", "hands"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise InputError(
                    f"{owner}.{name} contains NaN or inf; a reconstructor must bridge or "
                    "hold missing frames before handing motion on"
                )


@dataclass(frozen=True)
class GeometricTargets:
    """Per-frame, per-side robot-frame targets of the paper's section V.

    Optional fields are ``None`` when the extractor does not produce that term (the
    absolute-position baseline gives positions instead of directions); solvers skip
    absent terms.
    """

    sequence: str
    fps: float
    active: BoolArray  # (T, H) arm is retargeted (else held at the reference)
    palm_rotation_robot: FloatArray  # (T, H, 3, 3) target palm frame in the robot base
    upper_arm_dir_robot: FloatArray | None = None  # (T, H, 3) unit
    forearm_dir_robot: FloatArray | None = None  # (T, H, 3) unit
    elbow_flexion_rad: FloatArray | None = None  # (T, H), 0 = straight
    elbow_bend_dir_robot: FloatArray | None = None  # (T, H, 3) unit, orthogonal to upper arm
    elbow_bend_weight: FloatArray | None = None  # (T, H) observability in [0, 1]
    wrist_relation: FloatArray | None = None  # (T, 2) [r_x, r_y], shoulder-width units
    bilateral_weight: FloatArray | None = None  # (T,) 1 where the relation is evaluable
    elbow_position_robot: FloatArray | None = None  # (T, H, 3) [m] in the robot base
    wrist_position_robot: FloatArray | None = None  # (T, H, 3) [m] in the robot base
    palm_weight: FloatArray | None = None  # (T, H) hand-confidence weight in [0, 1]
    # The frame the targets are in (retarget_framework.frames): "torso" or "camera", and
    # A(t) (T, 3, 3) taking the person's camera-frame vectors to robot-base vectors. None
    # = the paper's fixed camera axes (R_CAMERA_TO_ROBOT).
    frame: str = "camera"
    camera_to_robot: FloatArray | None = None
    # C of eq. (11) per side (H, 3, 3), computed even when the extractor does not apply
    # it (the palm metrics score against it), and the frames it was taken from.
    palm_calibration_robot: FloatArray | None = None
    calibration_frames: tuple[tuple[int, ...], tuple[int, ...]] = ((), ())
    # per side: those frames were far from the reference, their arm pose corrected for
    calibration_arm_corrected: tuple[bool, bool] = (False, False)
    notes: tuple[str, ...] = ()  # warnings
    info: tuple[str, ...] = ()  # what the report says about the targets (not warnings)

    @property
    def frames(self) -> int:
        return int(self.active.shape[0])

    def camera_to_robot_rotations(self) -> FloatArray:
        """(T, 3, 3) A(t), the paper's constant axes when the extractor gave none."""
        if self.camera_to_robot is not None:
            return self.camera_to_robot
        return np.broadcast_to(R_CAMERA_TO_ROBOT, (self.frames, 3, 3)).copy()

    def __post_init__(self) -> None:
        owner = f"GeometricTargets[{self.sequence}]"
        _check("active", self.active, (None, N_HANDS), owner=owner)
        T = self.active.shape[0]
        _check("palm_rotation_robot", self.palm_rotation_robot, (T, N_HANDS, 3, 3), owner=owner)
        for name in (
            "upper_arm_dir_robot",
            "forearm_dir_robot",
            "elbow_bend_dir_robot",
            "elbow_position_robot",
            "wrist_position_robot",
        ):
            _check_optional(name, getattr(self, name), (T, N_HANDS, 3), owner=owner)
        for name in ("elbow_flexion_rad", "elbow_bend_weight", "palm_weight"):
            _check_optional(name, getattr(self, name), (T, N_HANDS), owner=owner)
        _check_optional("wrist_relation", self.wrist_relation, (T, 2), owner=owner)
        _check_optional("bilateral_weight", self.bilateral_weight, (T,), owner=owner)
        _check_optional("camera_to_robot", self.camera_to_robot, (T, 3, 3), owner=owner)
        _check_optional(
            "palm_calibration_robot", self.palm_calibration_robot, (N_HANDS, 3, 3), owner=owner
        )
        if self.frame not in ("torso", "camera"):
            raise InputError(f"{owner}.frame must be 'torso' or 'camera', got {self.frame!r}")

    @property
    def bilateral(self) -> bool:
        """True when both arms are active somewhere in the sequence."""
        return bool(np.any(self.active.all(axis=1)))


@dataclass(frozen=True)
class IKCandidates:
    """The few best valid final configurations of every frame, for a selection across
    time (:func:`retarget_framework.continuity.select_continuous`). Entry 0 of a frame is
    its own best (the paper's per-frame choice); missing entries are NaN (q, residual)."""

    q_arms: FloatArray  # (T, K, A) [rad]
    residual: FloatArray  # (T, K) final objective value [cost]; NaN = no such candidate
    converged: BoolArray  # (T, K)
    stage_residuals: FloatArray  # (T, K, 4)

    def __post_init__(self) -> None:
        _check("q_arms", self.q_arms, (None, None, None), owner="IKCandidates")
        T, K = self.q_arms.shape[:2]
        _check("residual", self.residual, (T, K), owner="IKCandidates")
        _check("converged", self.converged, (T, K), owner="IKCandidates")
        _check("stage_residuals", self.stage_residuals, (T, K, 4), owner="IKCandidates")


@dataclass(frozen=True)
class IKResult:
    """What an IK solver returns for a sequence."""

    q_arms: FloatArray  # (T, A) arm joint angles [rad], A = robot.arm_dof, in robot order
    residual: FloatArray  # (T,) final objective value per frame [cost]
    converged: BoolArray  # (T,) solve met its tolerance within the iteration budget
    stage_residuals: FloatArray | None = None  # (T, 4) objective after each of the 4 stages
    # (T,) no candidate gave a finite configuration inside the limits (or the frame's
    # targets were not finite): the frame holds the reference configuration and is also
    # marked not converged. None = the solver does not report it (no such frame).
    fallback: BoolArray | None = None
    # Each frame's few best candidates (a solver that keeps them), for the continuity
    # selection; None = only the per-frame choice above exists.
    candidates: IKCandidates | None = None

    def __post_init__(self) -> None:
        _check("q_arms", self.q_arms, (None, None), owner="IKResult")
        T = self.q_arms.shape[0]
        _check("residual", self.residual, (T,), owner="IKResult")
        _check("converged", self.converged, (T,), owner="IKResult")
        _check_optional("stage_residuals", self.stage_residuals, (T, 4), owner="IKResult")
        _check_optional("fallback", self.fallback, (T,), owner="IKResult")
        if self.candidates is not None and self.candidates.q_arms.shape[0] != T:
            raise InputError(
                f"IKResult.candidates hold {self.candidates.q_arms.shape[0]} frames, the result {T}"
            )


@dataclass(frozen=True)
class HandCommands:
    """Hand adapter output: channel commands and the discrete states behind them."""

    channels: FloatArray  # (T, H, n_channels) robot hand channel values
    states_raw: tuple[tuple[str, ...], tuple[str, ...]] | None = None  # per-frame classifier
    states: tuple[tuple[str, ...], tuple[str, ...]] | None = None  # decoded
    grasp_onset_frame: int | None = None
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class RobotTrajectory:
    """The product's output: a command trajectory with its provenance."""

    sequence: str
    q: FloatArray  # (T, C) commands, in the order of ``names``
    names: tuple[str, ...]  # (C,)
    fps: float  # [frames/s]
    t: FloatArray  # (T,) time stamps [s]
    residual: FloatArray  # (T,) per-frame solver residual [cost]
    hand_states: tuple[tuple[str, ...], tuple[str, ...]] | None = None

    @property
    def frames(self) -> int:
        return int(self.q.shape[0])

    def __post_init__(self) -> None:
        owner = f"RobotTrajectory[{self.sequence}]"
        _check("q", self.q, (None, len(self.names)), owner=owner)
        T = self.q.shape[0]
        _check("t", self.t, (T,), owner=owner)
        _check("residual", self.residual, (None,), owner=owner)
