"""The frames targets are expressed in: the person's torso frame and the robot's.

Arm-segment directions, elbow configuration and relative palm orientation are body-centred
notions, and a sign is defined relative to the signer's body. With ``targets.frame=torso``
(the default) every target is a camera-frame quantity of the person expressed in the
person's own torso frame, then placed in the robot's torso frame:

    v_robot(t) = R_torso_robot · R_torso_person(t)ᵀ · v_camera(t)

``targets.frame=camera`` is the paper's formulation (eq. 5): the person's torso frame is
taken to be the camera's axes, ``R_torso_person = R_CAMERA_TO_ROBOTᵀ``, so a person who
turns or leans turns the robot's arms with them. For a robot whose torso frame is its base
(the Haier S01), camera mode is exactly ``R_CAMERA_TO_ROBOT``.

Torso frames are (3, 3) with columns forward, left, up (the robot-aligned axes of
:data:`~retarget_framework.types.R_CAMERA_TO_ROBOT`), expressed in camera coordinates for
the person and in the robot base for the robot.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from retarget_framework.errors import ConfigError, choices
from retarget_framework.geometry import (
    EPS_LENGTH,
    BilateralRelation,
    bilateral_relation,
    image_bilateral_relation,
    unit,
)
from retarget_framework.rotations import smooth_rotations
from retarget_framework.temporal import frame_ranges
from retarget_framework.types import LEFT, R_CAMERA_TO_ROBOT, RIGHT, FloatArray

FRAMES: tuple[str, ...] = ("torso", "camera")
CAMERA_UP: FloatArray = np.array([0.0, -1.0, 0.0])  # OpenCV y points down
# Below this |sin| between the spine and the shoulder line the torso frame is undefined
# (a shoulder line along the spine is no body; it happens only with broken keypoints).
MIN_SPINE_SHOULDER_SIN = 0.2


def check_frame(frame: str, option: str = "targets.frame") -> str:
    if frame not in FRAMES:
        raise ConfigError(f"{option}={frame!r} is not a target frame; valid: {choices(FRAMES)}")
    return frame


class TorsoFrames(NamedTuple):
    """The person's torso frame per frame and how it was found."""

    rotation_camera: FloatArray  # (T, 3, 3) columns forward, left, up in camera coordinates
    spine_seen: np.ndarray  # (T,) bool: the hips were seen (else the spine was bridged or
    # taken from the camera's vertical)
    fallback: np.ndarray  # (T,) bool: undefined here, the camera's axes were used


def person_torso_frames(
    shoulders_camera: FloatArray,
    hips_camera: FloatArray | None,
    *,
    smoothing_frames: float = 0.0,
) -> TorsoFrames:
    """The person's torso frame from (T, H, 3) shoulders and (T, H, 3) hips [m, camera].

    up: the spine, hip midpoint → shoulder midpoint, where both hips are seen; between
    such frames the spine direction is interpolated, and with no hip ever seen it is the
    camera's vertical. left: the shoulder line (right → left shoulder) made orthogonal
    to the spine. forward = left × up.

    The spine leads because it is the rigid part of the torso: the shoulder line moves
    with the clavicles (a shrug tilts it by several degrees), and a frame led by it would
    tilt every arm target with each shrug. ``smoothing_frames`` is the σ [frames] of a
    Gaussian over time (the torso moves slowly; landmark noise does not), as the
    reconstruction smooths its root.

    Failure modes: with the hips cropped the frame has no roll or pitch (a lean is copied
    into the arms, as in camera mode); a person lying on their side with hips unseen has
    the shoulder line along the camera's vertical and the frame is undefined there. Frames
    where it is undefined (missing shoulders, the shoulder line along the spine) use the
    camera's axes and are flagged in ``fallback``.
    """
    shoulders = np.asarray(shoulders_camera, dtype=np.float64)
    T = shoulders.shape[0]
    mid_shoulder = 0.5 * (shoulders[:, LEFT] + shoulders[:, RIGHT])
    spine = np.full((T, 3), np.nan)
    seen = np.zeros(T, dtype=bool)
    if hips_camera is not None:
        hips = np.asarray(hips_camera, dtype=np.float64)
        mid_hip = 0.5 * (hips[:, LEFT] + hips[:, RIGHT])
        raw = mid_shoulder - mid_hip
        seen = np.all(np.isfinite(raw), axis=1) & (np.linalg.norm(raw, axis=1) > EPS_LENGTH)
        spine[seen] = unit(raw[seen])
    if seen.any():
        t = np.arange(T)
        spine = unit(np.stack([np.interp(t, t[seen], spine[seen, d]) for d in range(3)], axis=1))
    else:
        spine = np.broadcast_to(CAMERA_UP, (T, 3)).copy()
    lateral = shoulders[:, LEFT] - shoulders[:, RIGHT]
    along = np.sum(lateral * spine, axis=1, keepdims=True)
    left_raw = lateral - along * spine
    sin = np.linalg.norm(left_raw, axis=1) / np.maximum(np.linalg.norm(lateral, axis=1), 1e-12)
    defined = np.all(np.isfinite(left_raw), axis=1) & (sin > MIN_SPINE_SHOULDER_SIN)
    left = unit(np.where(defined[:, None], left_raw, 0.0))
    forward = np.cross(left, spine)
    R = np.stack([forward, left, spine], axis=-1)
    R[~defined] = R_CAMERA_TO_ROBOT.T
    R = smooth_rotations(R, smoothing_frames, defined)
    return TorsoFrames(R, seen, ~defined)


def camera_torso_frames(frames: int) -> FloatArray:
    """(T, 3, 3) the paper's assumption: the person's torso axes are the camera's."""
    return np.broadcast_to(R_CAMERA_TO_ROBOT.T, (frames, 3, 3)).copy()


def robot_torso_frame(shoulders_robot: FloatArray) -> FloatArray:
    """(3, 3) the robot's torso frame in its base from its (H, 3) shoulder positions at
    the reference: up = the base's vertical, left = the shoulder line made horizontal,
    forward = left × up. No frame role beyond the shoulders is needed."""
    up = np.array([0.0, 0.0, 1.0])
    lateral = np.asarray(shoulders_robot[LEFT] - shoulders_robot[RIGHT], dtype=np.float64)
    left = unit(lateral - lateral @ up * up)
    if np.linalg.norm(left) < 0.5:
        left = np.array([0.0, 1.0, 0.0])  # shoulders above each other: keep the base's axes
    return np.stack([np.cross(left, up), left, up], axis=-1)


def person_to_robot(torso_person_camera: FloatArray, torso_robot: FloatArray) -> FloatArray:
    """(T, 3, 3) A(t) = R_torso_robot · R_torso_person(t)ᵀ: camera-frame vectors of the
    person → robot-base vectors, the person's torso frame placed on the robot's."""
    return torso_robot[None] @ np.swapaxes(torso_person_camera, -1, -2)


def apply(A: FloatArray, v_camera: FloatArray) -> FloatArray:
    """(T, ...) ``A`` (T, 3, 3) applied to camera vectors (T, ..., 3) frame by frame."""
    v = np.asarray(v_camera, dtype=np.float64)
    extra = v.ndim - 2
    A_b = A.reshape(A.shape[0], *([1] * extra), 3, 3)
    return np.einsum("...ij,...j->...i", A_b, v)


def apply_rotations(A: FloatArray, R_camera: FloatArray) -> FloatArray:
    """(T, ..., 3, 3) frames (columns = axes in camera coordinates) in the robot base."""
    R = np.asarray(R_camera, dtype=np.float64)
    extra = R.ndim - 3
    return A.reshape(A.shape[0], *([1] * extra), 3, 3) @ R


class TargetFrame(NamedTuple):
    """The frame a run's targets are expressed in, per frame."""

    name: str  # "torso" or "camera"
    camera_to_robot: FloatArray  # (T, 3, 3) A(t): person camera vectors -> robot base
    torso: TorsoFrames | None  # the person's torso frames (None in camera mode)
    notes: tuple[str, ...]  # warnings (hips never seen, undefined frames)

    def describe(self) -> str:
        """One line for the report."""
        if self.torso is None:
            return "target frame: camera axes (the paper's eq. 5; the torso's turns are copied)"
        T = self.torso.spine_seen.shape[0]
        return (
            f"target frame: the person's torso (spine from the hips seen in "
            f"{int(self.torso.spine_seen.sum())} of {T} frames), placed on the robot's torso"
        )


def target_frame(
    shoulders_camera: FloatArray,
    hips_camera: FloatArray | None,
    robot_shoulders_reference: FloatArray,
    frame: str,
    *,
    smoothing_frames: float = 0.0,
) -> TargetFrame:
    """The :class:`TargetFrame` of ``frame`` (``torso`` or ``camera``) for a motion's
    (T, H, 3) shoulders and hips [m, camera] and the robot's (H, 3) reference shoulders."""
    check_frame(frame)
    T = shoulders_camera.shape[0]
    torso_robot = robot_torso_frame(robot_shoulders_reference)
    if frame == "camera":
        return TargetFrame(frame, person_to_robot(camera_torso_frames(T), torso_robot), None, ())
    torso = person_torso_frames(shoulders_camera, hips_camera, smoothing_frames=smoothing_frames)
    notes = []
    if not torso.spine_seen.any():
        notes.append(
            "targets.frame=torso: the hips are never seen, so the torso frame's up axis is the "
            "camera's vertical: the person's turns are removed from the targets, a lean is not"
        )
    if torso.fallback.any():
        notes.append(
            f"targets.frame=torso: the torso frame is undefined on {int(torso.fallback.sum())} "
            f"frame(s) ({frame_ranges(torso.fallback)}; shoulders missing or along the spine): "
            "the camera's axes are used there"
        )
    return TargetFrame(
        frame, person_to_robot(torso.rotation_camera, torso_robot), torso, tuple(notes)
    )


def human_bilateral_relation(
    shoulders_camera: FloatArray,
    wrists_camera: FloatArray,
    frame: str,
    camera_to_robot: FloatArray,
    *,
    height_bound: float | None = None,
) -> BilateralRelation:
    """Eq. (7) for the person in the run's target frame (``camera_to_robot``: A(t)).

    Camera frame: the paper's image-space relation (what a viewer of the video sees,
    :func:`~retarget_framework.geometry.image_bilateral_relation`). Torso frame: the
    wrists' offset in the person's frontal plane (torso lateral and up), which a turn of
    the torso does not foreshorten; robot-base axes after the placement on the robot.
    """
    if check_frame(frame) == "camera":
        return image_bilateral_relation(shoulders_camera, wrists_camera, height_bound=height_bound)
    A = camera_to_robot
    return bilateral_relation(
        apply(A, shoulders_camera), apply(A, wrists_camera), height_bound=height_bound
    )
