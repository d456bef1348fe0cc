"""A small kinematic human: rigid torso, two 7-DoF arms and 21-landmark hands.

Everything is computed in the *body frame*: origin at the midpoint of the shoulders of
the upright person, axes x forward (toward the camera of a frontal view), y to the
person's left, z up — the robot-aligned axes of
:data:`retarget_framework.types.R_CAMERA_TO_ROBOT`, so a person facing the camera maps to
camera coordinates with ``R_CAMERA_TO_ROBOT.T`` and a translation.

The arms and hands are posed on the upright torso (:func:`forward_kinematics`); a torso
orientation (:func:`turn_torso`: yaw, pitch, roll about the hip midpoint) then carries
shoulders, neck, nose, arms and hands with it, and the pelvis follows the yaw only.

Positions come from joint angles through forward kinematics, so every segment keeps its
length in every frame. One canonical *right* arm and hand are modelled; the left side is
their mirror image through the sagittal plane (y -> -y), so both sides take the same
anatomical angles (flexion, abduction, internal rotation, pronation...) and mirror each
other exactly.

Arm angles (:data:`ARM_ANGLES`, radians, per side):

- ``shoulder_flex``: forward elevation of the upper arm about the lateral axis;
- ``shoulder_abd``: abduction away from the body in the frontal plane;
- ``shoulder_rot``: internal rotation of the humerus about its own axis (forearm
  swings toward the midline when the elbow is bent);
- ``elbow_flex``: 0 = straight;
- ``pronation``: forearm twist, 0 = palm facing the thigh in the hanging posture,
  positive turns the palm backward/down (pronation), negative forward/up (supination);
- ``wrist_flex``: palmar flexion (+) / extension (-);
- ``wrist_dev``: ulnar (+) / radial (-) deviation.

Hand angles (:data:`HAND_ANGLES`, radians, per hand): for index, middle, ring and little,
``splay`` (toward the little finger +) and the MCP, PIP and DIP flexions; for the thumb,
CMC abduction from the index metacarpal in the palm plane, opposition (rotation of the
thumb out of the palm plane, palmar), MCP and IP flexion.

The hand frame of the canonical right hand: x distal (wrist -> middle MCP), y ulnar
(index -> little side), z = x × y palmar; it is exactly the frame
:func:`retarget_framework.geometry.palm_frames` measures.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from retarget_framework.types import (
    HAND_INDEX,
    HAND_LITTLE,
    HAND_MIDDLE,
    HAND_RING,
    HAND_THUMB,
    N_HAND_LANDMARKS,
    R_CAMERA_TO_ROBOT,
    FloatArray,
)

ARM_ANGLES: tuple[str, ...] = (
    "shoulder_flex",
    "shoulder_abd",
    "shoulder_rot",
    "elbow_flex",
    "pronation",
    "wrist_flex",
    "wrist_dev",
)
N_ARM = len(ARM_ANGLES)
# Active range of motion of an adult [deg] per arm angle (the usual clinical norms,
# AAOS / Norkin & White, with their generous ends): every keyframe of the library lies
# inside, so every sampled pose does (minimum-jerk blends of two keys never overshoot).
ARM_RANGES_DEG: dict[str, tuple[float, float]] = {
    "shoulder_flex": (-50.0, 180.0),  # extension (-) / forward flexion (+)
    "shoulder_abd": (-30.0, 180.0),  # adduction across the body (-) / abduction (+)
    "shoulder_rot": (-90.0, 90.0),  # external (-) / internal (+) rotation
    "elbow_flex": (0.0, 150.0),
    "pronation": (-90.0, 90.0),  # supination (-) / pronation (+)
    "wrist_flex": (-70.0, 80.0),  # extension (-) / palmar flexion (+)
    "wrist_dev": (-25.0, 35.0),  # radial (-) / ulnar (+) deviation
}
TORSO_ANGLES: tuple[str, ...] = ("yaw", "pitch", "roll")
# Torso orientation of a standing adult [deg]: yaw turns the whole body (pelvis with it),
# pitch is trunk flexion at the hips and lumbar spine (extension < 0), roll lateral flexion.
TORSO_RANGES_DEG: dict[str, tuple[float, float]] = {
    "yaw": (-60.0, 60.0),  # + toward the person's left
    "pitch": (-20.0, 60.0),  # + leaning forward
    "roll": (-30.0, 30.0),  # + leaning toward the person's right
}

FINGERS: tuple[str, ...] = ("index", "middle", "ring", "little")
FINGER_LANDMARKS: tuple[tuple[int, ...], ...] = (HAND_INDEX, HAND_MIDDLE, HAND_RING, HAND_LITTLE)
HAND_ANGLES: tuple[str, ...] = (
    *(f"{f}_{j}" for f in FINGERS for j in ("splay", "mcp", "pip", "dip")),
    "thumb_abd",
    "thumb_opp",
    "thumb_mcp",
    "thumb_ip",
)
N_HAND = len(HAND_ANGLES)
_THUMB = 4 * len(FINGERS)  # offset of the thumb block in a hand-angle vector

MIRROR_SAGITTAL: FloatArray = np.diag([1.0, -1.0, 1.0])  # body frame y -> -y
R_BODY_TO_CAMERA: FloatArray = R_CAMERA_TO_ROBOT.T  # body axes = robot-aligned axes

# Right hand frame in the right forearm frame with every arm angle zero: fingers down
# (x = -z_body), index in front of the little finger (y = -x_body), palm toward the
# thigh (z = +y_body, medial). Columns are the hand axes; det = +1.
R_FOREARM_TO_HAND_REST: FloatArray = np.array(
    [[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]], dtype=np.float64
)


@dataclass(frozen=True)
class HandDimensions:
    """Adult hand geometry [m] in the right hand frame (x distal, y ulnar, z palmar).

    Phalanx lengths follow anthropometric means for an adult hand of ~0.18-0.19 m
    (wrist crease to middle fingertip).
    """

    # MCP joints of index, middle, ring, little; slight palmar arch at the borders.
    mcp: tuple[tuple[float, float, float], ...] = (
        (0.084, -0.023, 0.003),
        (0.088, 0.000, 0.000),
        (0.083, 0.019, 0.002),
        (0.074, 0.036, 0.006),
    )
    # proximal, middle, distal phalanx of index, middle, ring, little
    phalanges: tuple[tuple[float, float, float], ...] = (
        (0.040, 0.023, 0.019),
        (0.045, 0.027, 0.020),
        (0.042, 0.026, 0.020),
        (0.033, 0.019, 0.018),
    )
    thumb_cmc: tuple[float, float, float] = (0.022, -0.019, 0.010)
    # metacarpal (CMC -> MCP), proximal (MCP -> IP), distal (IP -> tip)
    thumb: tuple[float, float, float] = (0.045, 0.032, 0.026)

    @property
    def length(self) -> float:
        """Wrist to middle fingertip with the fingers straight [m]."""
        return float(self.mcp[1][0] + sum(self.phalanges[1]))


@dataclass(frozen=True)
class BodyDimensions:
    """Rigid torso and arm segment lengths [m], body frame offsets from the shoulder midpoint."""

    shoulder_width: float = 0.38  # between the glenohumeral joint centres
    upper_arm: float = 0.30
    forearm: float = 0.25
    neck: tuple[float, float, float] = (-0.01, 0.0, 0.04)
    nose: tuple[float, float, float] = (0.10, 0.0, 0.22)
    chin: tuple[float, float, float] = (0.08, 0.0, 0.13)
    hip_width: float = 0.20
    hip_drop: float = 0.50  # hips below the shoulder line
    chest_front: float = 0.11  # front of the chest ahead of the shoulder line
    hand: HandDimensions = field(default_factory=HandDimensions)

    @property
    def shoulder_right_body(self) -> FloatArray:
        return np.array([0.0, -self.shoulder_width / 2.0, 0.0])

    @property
    def hip_midpoint_body(self) -> FloatArray:
        """(3,) the torso's pivot [m, body frame]: straight below the shoulder midpoint."""
        return np.array([0.0, 0.0, -self.hip_drop])


class Pose(NamedTuple):
    """Forward kinematics of a sequence; every array in the body frame [m], H = (left, right)."""

    neck: FloatArray  # (T, 3)
    nose: FloatArray  # (T, 3)
    shoulders: FloatArray  # (T, H, 3)
    elbows: FloatArray  # (T, H, 3)
    wrists: FloatArray  # (T, H, 3)
    hips: FloatArray  # (T, H, 3)
    hands: FloatArray  # (T, H, 21, 3); landmark 0 is the wrist
    hand_rotations: FloatArray  # (T, H, 3, 3) palm frames (columns x, y, z)


def rot_x(a: FloatArray) -> FloatArray:
    """(..., 3, 3) rotations about x by angles (...) [rad]."""
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([o, z, z, z, c, -s, z, s, c], axis=-1).reshape(*np.shape(a), 3, 3)


def rot_y(a: FloatArray) -> FloatArray:
    """(..., 3, 3) rotations about y by angles (...) [rad]."""
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, z, s, z, o, z, -s, z, c], axis=-1).reshape(*np.shape(a), 3, 3)


def rot_z(a: FloatArray) -> FloatArray:
    """(..., 3, 3) rotations about z by angles (...) [rad]."""
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, -s, z, s, c, z, z, z, o], axis=-1).reshape(*np.shape(a), 3, 3)


def _toward(a: FloatArray) -> FloatArray:
    """Rotation turning +x toward +z by ``a`` (about -y): flexion in a finger or hand frame."""
    return rot_y(-a)


def hand_landmarks_local(angles: FloatArray, dims: HandDimensions) -> FloatArray:
    """(..., 21, 3) right-hand landmarks in the hand frame from (..., N_HAND) angles [rad]."""
    angles = np.asarray(angles, dtype=np.float64)
    out = np.zeros((*angles.shape[:-1], N_HAND_LANDMARKS, 3))
    ex = np.array([1.0, 0.0, 0.0])
    for f, ids in enumerate(FINGER_LANDMARKS):
        splay, mcp, pip, dip = (angles[..., 4 * f + j] for j in range(4))
        base = rot_z(splay)
        point = np.broadcast_to(np.asarray(dims.mcp[f]), (*out.shape[:-2], 3)).copy()
        out[..., ids[0], :] = point
        cumulative = np.zeros_like(mcp)
        for k, (flex, length) in enumerate(zip((mcp, pip, dip), dims.phalanges[f], strict=True)):
            cumulative = cumulative + flex
            direction = (base @ _toward(cumulative)) @ ex
            point = point + length * direction
            out[..., ids[k + 1], :] = point
    abd, opp, t_mcp, t_ip = (angles[..., _THUMB + j] for j in range(4))
    # Metacarpal direction e1 and pad direction e2 span the thumb's flexion plane; the
    # opposition turns both about the distal axis, carrying the flexion across the palm.
    r_opp = rot_x(-opp)
    e1 = r_opp @ np.stack([np.cos(abd), -np.sin(abd), np.zeros_like(abd)], axis=-1)[..., None]
    e2 = r_opp @ np.array([0.0, 0.0, 1.0])
    e1 = e1[..., 0]
    point = np.broadcast_to(np.asarray(dims.thumb_cmc), (*out.shape[:-2], 3)).copy()
    out[..., HAND_THUMB[0], :] = point
    cumulative = np.zeros_like(abd)
    for k, (flex, length) in enumerate(
        zip((np.zeros_like(abd), t_mcp, t_ip), dims.thumb, strict=True)
    ):
        cumulative = cumulative + flex
        direction = np.cos(cumulative)[..., None] * e1 + np.sin(cumulative)[..., None] * e2
        point = point + length * direction
        out[..., HAND_THUMB[k + 1], :] = point
    return out


class ArmChain(NamedTuple):
    """Canonical right-arm forward kinematics in the body frame [m]."""

    elbow: FloatArray  # (..., 3)
    wrist: FloatArray  # (..., 3)
    hand_rotation: FloatArray  # (..., 3, 3) hand frame, columns x distal, y ulnar, z palmar


def right_arm_fk(angles: FloatArray, dims: BodyDimensions) -> ArmChain:
    """Forward kinematics of the canonical right arm from (..., 7) angles [rad]."""
    angles = np.asarray(angles, dtype=np.float64)
    flex, abd, rot, elbow, pron, wflex, wdev = (angles[..., j] for j in range(N_ARM))
    down = np.array([0.0, 0.0, -1.0])
    # Right side: abduction toward -y, internal rotation swings the forearm toward +y.
    R_upper = rot_y(-flex) @ rot_x(-abd) @ rot_z(rot)
    R_fore = R_upper @ rot_y(-elbow) @ rot_z(pron)
    p_elbow = dims.shoulder_right_body + dims.upper_arm * (R_upper @ down)
    p_wrist = p_elbow + dims.forearm * (R_fore @ down)
    R_hand = R_fore @ R_FOREARM_TO_HAND_REST @ rot_z(wdev) @ _toward(wflex)
    return ArmChain(p_elbow, p_wrist, R_hand)


def forward_kinematics(arm: FloatArray, hand: FloatArray, dims: BodyDimensions) -> Pose:
    """Full-body pose from arm angles (T, H, 7) and hand angles (T, H, N_HAND) [rad]."""
    arm = np.asarray(arm, dtype=np.float64)
    hand = np.asarray(hand, dtype=np.float64)
    T = arm.shape[0]
    chain = right_arm_fk(arm, dims)  # (T, H, ...) both sides through the right chain
    local = hand_landmarks_local(hand, dims.hand)  # (T, H, 21, 3)
    hands = chain.wrist[..., None, :] + np.einsum("thij,thkj->thki", chain.hand_rotation, local)
    shoulders = np.broadcast_to(dims.shoulder_right_body, (T, 2, 3)).copy()
    elbows, wrists = chain.elbow.copy(), chain.wrist.copy()
    rotations = chain.hand_rotation.copy()
    hips = np.broadcast_to(np.array([0.0, -dims.hip_width / 2, -dims.hip_drop]), (T, 2, 3)).copy()
    # Index 0 is the left side: mirror the canonical chain through the sagittal plane.
    M = MIRROR_SAGITTAL
    for arr in (shoulders, elbows, wrists, hips):
        arr[:, 0] = arr[:, 0] @ M
    hands[:, 0] = hands[:, 0] @ M
    # Mirrored axes keep x (distal) and y (ulnar); the right-handed z of the mirrored
    # hand is then its dorsal normal, as palm_frames measures it.
    rotations[:, 0] = M @ rotations[:, 0] @ np.diag([1.0, 1.0, -1.0])
    neck = np.broadcast_to(np.asarray(dims.neck), (T, 3)).copy()
    nose = np.broadcast_to(np.asarray(dims.nose), (T, 3)).copy()
    return Pose(neck, nose, shoulders, elbows, wrists, hips, hands, rotations)


def torso_rotation(torso: FloatArray) -> FloatArray:
    """(..., 3, 3) torso orientation in the body frame from (..., 3) yaw, pitch, roll [rad].

    ``R = Rz(yaw) · Ry(pitch) · Rx(roll)``: the person turns about the vertical (yaw > 0
    toward their left), then leans forward about their own lateral axis (pitch > 0), then
    sideways about their own forward axis (roll > 0 toward their right). Its columns are
    the torso's forward, left and up axes — the frame built from the shoulders (left) and
    the spine from the hip midpoint to the shoulder midpoint (up).
    """
    torso = np.asarray(torso, dtype=np.float64)
    yaw, pitch, roll = (torso[..., j] for j in range(3))
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def turn_torso(pose: Pose, torso: FloatArray, dims: BodyDimensions) -> Pose:
    """``pose`` (on the upright torso) with the torso turned and leaned by (T, 3) yaw,
    pitch, roll [rad] (:func:`torso_rotation`) about the hip midpoint.

    The pivot is the hip midpoint because that is where a standing person turns and bends
    (hips and lumbar spine): the feet and pelvis stay where they are while the shoulders
    travel, so a forward lean brings the head and shoulders toward the camera as it does
    in real clips. A pivot at the shoulder midpoint would keep the shoulders fixed in
    space and swing the hips backward instead. Shoulders, neck, nose, arms, hands and the
    palm frames turn rigidly with the torso; the hip joint centres follow the yaw only
    (a standing person turns with the pelvis, while a lean bends above it and leaves the
    pelvis level). The hip midpoint is the pivot, so the spine from it to the shoulder
    midpoint is exactly the torso's up axis and the frame built from the shoulders and
    hips recovers :func:`torso_rotation` exactly.
    """
    R = torso_rotation(torso)  # (T, 3, 3)
    pivot = dims.hip_midpoint_body

    def carry(points: FloatArray, rotation: FloatArray) -> FloatArray:
        # points (T, ..., 3); rotation (T, 3, 3) applied about the pivot
        extra = points.ndim - 2
        r = rotation.reshape(rotation.shape[0], *([1] * extra), 3, 3)
        return pivot + (r @ (points - pivot)[..., None])[..., 0]

    yaw_only = rot_z(np.asarray(torso, dtype=np.float64)[:, 0])
    return Pose(
        neck=carry(pose.neck, R),
        nose=carry(pose.nose, R),
        shoulders=carry(pose.shoulders, R),
        elbows=carry(pose.elbows, R),
        wrists=carry(pose.wrists, R),
        hips=carry(pose.hips, yaw_only),
        hands=carry(pose.hands, R),
        hand_rotations=R[:, None] @ pose.hand_rotations,
    )
