"""The rig's kinematic chain in torch: its parameters, limits and fixed frames, and the
forward kinematics of arm and hand (the readable reference the compiled
:mod:`.kinematics` is tested against).

Frames and conventions
----------------------
*Torso frame* (MHR's axes): X = the person's left, Y = up, Z = forward (out of the chest).
``root_rotation`` (T, 3, 3) has the torso axes as columns in camera coordinates (OpenCV:
x right, y down, z forward); a person upright and facing the camera has
``diag(1, -1, -1)`` (:data:`R_FACING_CAMERA`, SAM 3D Body's y/z flip).
``root_translation`` (T, 3) [m] is the torso origin, the neck (base of the neck), in
camera coordinates. Index 0 is the person's left side.

Both sides share one *canonical* chain written for the left side; the right side is its
mirror through the sagittal plane (torso X → −X), so equal parameter values give mirror
poses (MHR's hands share one mean for both sides the same way).

Arm chain per side (``arms`` (T, 2, 10) [rad], :data:`ARM_DOF_NAMES` order, MHR's):

- clavicle ``Rz(rz)·Ry(ry)·Rx(rx)`` about the neck, in torso axes, turns the rest
  neck→shoulder vector: rz > 0 elevates, ry > 0 retracts the shoulder;
- upper arm, rest frame x = down (distal), y = forward, z = medial; XYZ Euler
  (twist, ry, rz): twist > 0 = internal rotation, ry > 0 = abduction (the only gimbal
  lock, ry = ±π/2, is the arm pointing exactly sideways/medially), rz > 0 = flexion
  (forward elevation) — with all zero the arm hangs, palm toward the thigh;
- ``elbow_bend`` about the upper arm's z: > 0 flexes the forearm forward;
- hand = forearm · Rx(lowarm_twist) · Rz(wrist_rz) · Ry(wrist_ry) (SAM 3D Body's local
  wrist XZY order): twist > 0 pronates, wrist_rz > 0 = radial deviation, wrist_ry > 0 =
  extension.

Hand frame (canonical left hand): x distal (wrist → middle MCP), y radial (toward the
thumb), z palmar. Long fingers: MCP ``F·Rz·Ry·Rx`` with rest frame F = (x, palmar,
ulnar), so rz > 0 flexes and ry > 0 deviates radially; PIP, DIP hinges rz > 0 flex.
Thumb: ``thumb0`` (ry, rz) swings wrist → landmark 1 (MHR's thumb0 has no keypoint),
``thumb1`` (3-DoF) at landmark 1, ``thumb2``/``thumb3`` hinges (MCP, IP).

Limits: arm parameters and finger DoFs go through the same smooth saturation
(:func:`~retarget_plugins.human.hand_block.soft_limit`: identity inside the limits minus a
0.1 rad margin, tanh in the margin), so the optimiser works unconstrained and every
effective angle stays within its anatomical range.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch

from retarget_framework.types import (
    HAND_INDEX,
    HAND_LITTLE,
    HAND_MIDDLE,
    HAND_RING,
    HAND_THUMB,
    HAND_WRIST,
    N_HAND_LANDMARKS,
    FloatArray,
)
from retarget_plugins.human import hand_block
from retarget_plugins.human.rig.kinematics import FINGER_DOF0, THUMB_DOFS
from retarget_plugins.human.rig.shape import (
    SIDE_MIRROR,
    THUMB1_FLEXION_DIRECTION,
    THUMB1_REST_DIRECTION,
    RigShape,
)
from retarget_plugins.human.rotations import euler_xyz_to_matrix, rot_x, rot_y, rot_z

ARM_DOF_NAMES: tuple[str, ...] = (
    "clavicle_rx",
    "clavicle_ry",
    "clavicle_rz",
    "uparm_twist",
    "uparm_ry",
    "uparm_rz",
    "elbow_bend",
    "lowarm_twist",
    "wrist_ry",
    "wrist_rz",
)
N_ARM = len(ARM_DOF_NAMES)
# arms (T, 2, 10) flattened: left side first (index 0 = the person's left).
ARM_PARAMETER_NAMES: tuple[str, ...] = tuple(f"{p}_{n}" for p in ("l", "r") for n in ARM_DOF_NAMES)
# MHR model-parameter indices of arms[:, 0] (left) and arms[:, 1] (right), formats.md §1.3.
ARM_MODEL_INDEX: tuple[tuple[int, ...], tuple[int, ...]] = (
    tuple(range(40, 50)),
    tuple(range(30, 40)),
)
# Per-side hand DoF names (T, 2, 27) in MHR's joint order, e.g. "l_pinky1_rx".
HAND_PARAMETER_NAMES: tuple[str, ...] = tuple(
    f"{p}_{n}" for p in ("l", "r") for n in hand_block.HAND_DOF_NAMES
)

ARM_LIMITS: FloatArray = np.array(
    [
        (-0.35, 0.35),  # clavicle_rx
        (-0.45, 0.45),  # clavicle_ry: protraction (-) / retraction (+)
        (-0.25, 0.60),  # clavicle_rz: depression (-) / elevation (+)
        (-1.50, 1.50),  # uparm_twist: external (-) / internal (+) rotation
        (-0.90, 1.50),  # uparm_ry: adduction across the body (-) / abduction (+)
        (-1.00, 3.00),  # uparm_rz: extension (-) / flexion (+), overhead at ~π
        (-0.10, 2.60),  # elbow_bend: slight hyperextension to ~150° flexion
        (-1.60, 1.60),  # lowarm_twist: supination (-) / pronation (+)
        (-1.20, 1.10),  # wrist_ry: palmar flexion (-) / extension (+)
        (-0.60, 0.40),  # wrist_rz: ulnar (-) / radial (+) deviation
    ]
)  # (10, 2) [rad]

R_FACING_CAMERA: FloatArray = np.diag([1.0, -1.0, -1.0])  # torso axes of an upright person
# facing the camera, in camera coordinates
# Upper-arm rest frame in the (canonical) clavicle frame: columns x down, y forward, z medial.
R_UPARM_REST: FloatArray = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
# Long-finger rest frame in the hand frame: columns x distal, y palmar, z ulnar.
R_FINGER_REST: FloatArray = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

# The long fingers' landmarks in OpenPose order (index, middle, ring, little), the order of
# :data:`~.kinematics.FINGER_DOF0`.
FINGER_LANDMARKS = (HAND_INDEX, HAND_MIDDLE, HAND_RING, HAND_LITTLE)
_THUMB0, _THUMB1, _THUMB2, _THUMB3 = THUMB_DOFS  # DoF offsets of the thumb joints


class ChainConstants(NamedTuple):
    """RigShape and the fixed frames as tensors of one dtype (a model builds them once per
    dtype)."""

    arm_lo: torch.Tensor
    arm_hi: torch.Tensor
    arm_m: torch.Tensor
    side: torch.Tensor  # (2, 3) mirror signs
    clavicle: torch.Tensor  # (2, 3) canonical
    upper_arm: torch.Tensor  # (2, 1)
    forearm: torch.Tensor  # (2, 1)
    uparm_rest: torch.Tensor  # (3, 3)
    finger_rest: torch.Tensor  # (3, 3)
    finger_mcp: torch.Tensor  # (2, 4, 3)
    phalanges: torch.Tensor  # (2, 4, 3)
    thumb0_rest: torch.Tensor  # (2, 3, 3)
    thumb_cmc_length: torch.Tensor  # (2, 1)
    thumb01: torch.Tensor  # (2, 3, 3) thumb1 rest frame in the swung thumb0 frame
    thumb_segments: torch.Tensor  # (2, 3)
    scale: float


def _frame(x: FloatArray, toward: FloatArray) -> FloatArray:
    """Rotation with columns x = unit(x), y = toward ⟂ x, z = x × y."""
    x = x / np.linalg.norm(x)
    y = toward - np.dot(toward, x) * x
    y = y / np.linalg.norm(y)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def rest_frames(shape: RigShape) -> dict[str, FloatArray]:
    """The fixed frames of the chain: mirror signs, rest frames of the upper arm, long
    fingers and thumb (thumb0 (2, 3, 3) from each hand's CMC, thumb1 in it)."""
    thumb0 = np.stack([_frame(c, np.array([0.0, 0.0, 1.0])) for c in shape.thumb_cmc])
    thumb1 = _frame(THUMB1_REST_DIRECTION, THUMB1_FLEXION_DIRECTION)
    return {
        "side": SIDE_MIRROR,
        "uparm_rest": R_UPARM_REST,
        "finger_rest": R_FINGER_REST,
        "thumb0_rest": thumb0,
        "thumb01": np.swapaxes(thumb0, -1, -2) @ thumb1,
    }


def chain_constants(shape: RigShape, dtype: torch.dtype) -> ChainConstants:
    """The chain's constants for ``shape`` (lengths unscaled; ``scale`` apart) in ``dtype``."""

    def t(a: Any) -> torch.Tensor:
        return torch.as_tensor(np.asarray(a, dtype=np.float64), dtype=dtype)

    lo, hi = t(ARM_LIMITS[:, 0]), t(ARM_LIMITS[:, 1])
    rest = rest_frames(shape)
    return ChainConstants(
        arm_lo=lo,
        arm_hi=hi,
        arm_m=hand_block.limit_margin(lo, hi),
        side=t(SIDE_MIRROR),
        clavicle=t(shape.clavicle * SIDE_MIRROR),
        upper_arm=t(shape.upper_arm[:, None]),
        forearm=t(shape.forearm[:, None]),
        uparm_rest=t(R_UPARM_REST),
        finger_rest=t(R_FINGER_REST),
        finger_mcp=t(shape.finger_mcp),
        phalanges=t(shape.finger_phalanges),
        thumb0_rest=t(rest["thumb0_rest"]),
        thumb_cmc_length=t(np.linalg.norm(shape.thumb_cmc, axis=-1)[:, None]),
        thumb01=t(rest["thumb01"]),
        thumb_segments=t(shape.thumb_segments),
        scale=float(shape.scale),
    )


class ArmChain(NamedTuple):
    """Canonical-side arm forward kinematics (torso axes, neck origin, before mirroring)."""

    shoulder: torch.Tensor  # (T, 2, 3) [m]
    elbow: torch.Tensor  # (T, 2, 3)
    wrist: torch.Tensor  # (T, 2, 3)
    clavicle: torch.Tensor  # (T, 2, 3, 3) clavicle frame
    upper: torch.Tensor  # (T, 2, 3, 3) upper-arm frame (x distal)
    forearm: torch.Tensor  # (T, 2, 3, 3) forearm frame before the twist
    hand: torch.Tensor  # (T, 2, 3, 3) hand frame (x distal, y radial, z palmar)


def arm_chain(c: ChainConstants, angles: torch.Tensor) -> ArmChain:
    """Canonical arm FK from effective angles (T, 2, 10) [rad], constants ``c`` in their dtype."""
    R_clav = euler_xyz_to_matrix(angles[..., 0:3])
    shoulder = c.scale * (R_clav @ c.clavicle[..., None])[..., 0]
    R_up = R_clav @ c.uparm_rest @ euler_xyz_to_matrix(angles[..., 3:6])
    elbow = shoulder + c.scale * c.upper_arm * R_up[..., :, 0]
    R_fore = R_up @ rot_z(angles[..., 6])
    wrist = elbow + c.scale * c.forearm * R_fore[..., :, 0]
    R_hand = R_fore @ rot_x(angles[..., 7]) @ rot_z(angles[..., 9]) @ rot_y(angles[..., 8])
    return ArmChain(shoulder, elbow, wrist, R_clav, R_up, R_fore, R_hand)


def hand_points(c: ChainConstants, dofs: torch.Tensor) -> torch.Tensor:
    """(T, 2, 21, 3) canonical-hand-frame landmarks [m] from limited DoFs (T, 2, 27),
    constants ``c`` in their dtype."""
    lead = dofs.shape[:-1]
    out: list[torch.Tensor | None] = [None] * N_HAND_LANDMARKS
    out[HAND_WRIST] = torch.zeros(*lead, 3, dtype=dofs.dtype)
    # The four long fingers as one batch (T, 2, 4, ...).
    base = torch.as_tensor(FINGER_DOF0)
    mcp_angles = dofs[..., base[:, None] + torch.arange(3)]  # (T, 2, 4, 3)
    R = c.finger_rest @ euler_xyz_to_matrix(mcp_angles)
    p = c.finger_mcp.expand(*lead, 4, 3)
    points = [p]
    for k in range(3):
        if k > 0:
            R = R @ rot_z(dofs[..., base + 2 + k])
        p = p + c.phalanges[..., k, None] * R[..., :, 0]
        points.append(p)
    for f, ids in enumerate(FINGER_LANDMARKS):
        for k, i in enumerate(ids):
            out[i] = points[k][..., f, :]
    zero = torch.zeros_like(dofs[..., 0])
    R = c.thumb0_rest @ euler_xyz_to_matrix(
        torch.stack([zero, dofs[..., _THUMB0], dofs[..., _THUMB0 + 1]], dim=-1)
    )
    p = c.thumb_cmc_length * R[..., :, 0]
    out[HAND_THUMB[0]] = p
    R = R @ c.thumb01 @ euler_xyz_to_matrix(dofs[..., _THUMB1 : _THUMB1 + 3])
    for k, i in enumerate(HAND_THUMB[1:]):
        if k > 0:
            R = R @ rot_z(dofs[..., (_THUMB2, _THUMB3)[k - 1]])
        p = p + c.thumb_segments[..., k, None] * R[..., :, 0]
        out[i] = p
    return c.scale * torch.stack(out, dim=-2)  # type: ignore[arg-type]
