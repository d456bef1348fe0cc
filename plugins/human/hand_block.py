"""MHR's 54-dim continuous hand-pose block and its 27 finger DoFs (``formats.md`` §1.4).

Layout (16 joints, MHR's order, ``[3,1,1,3,1,1,3,1,1,3,1,1,2,3,1,1]`` DoFs each)::

    pinky1(6) pinky2(2) pinky3(2) ring1(6) ring2(2) ring3(2) middle1(6) middle2(2)
    middle3(2) index1(6) index2(2) index3(2) thumb0(4) thumb1(6) thumb2(2) thumb3(2)

A 3-DoF joint is stored as a 6-D rotation (the first two matrix columns, unnormalised),
decoded by Gram-Schmidt and read back as XYZ Euler angles ``(rx, ry, rz)``; a hinge is
stored as ``(sin, cos)`` and decoded with ``atan2`` (``thumb0`` is two hinges, ry then
rz). :func:`block_to_euler` / :func:`euler_to_block` are exactly SAM 3D Body's
``compact_cont_to_model_params_hand`` / ``compact_model_params_to_cont_hand``.

Anatomical limits (:data:`HAND_DOF_LIMITS`) are applied by :func:`decode` with
:func:`soft_limit`: the identity inside ``[lo + m, hi − m]`` and a tanh saturation in the
margins ``m``, so every decoded DoF lies within its limits (reaching one only when
saturated beyond float precision), the map is C² and strictly increasing (no dead
gradient as with a hard clamp), and in-range DoFs are reproduced exactly
(``decode(encode(dofs)) == dofs``). The wrap of the angle representation at ±π lies
outside every range, so the saturation is reached first.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from retarget_plugins.human.rotations import (
    EPS_NORM,
    euler_xyz_to_matrix,
    matrix_to_euler_xyz,
    matrix_to_rotation_6d,
    rotation_6d_to_matrix,
)

HAND_JOINTS: tuple[str, ...] = (
    "pinky1", "pinky2", "pinky3", "ring1", "ring2", "ring3", "middle1", "middle2", "middle3",
    "index1", "index2", "index3", "thumb0", "thumb1", "thumb2", "thumb3",
)  # fmt: skip
# Euler axes each joint actuates, in the block's order.
HAND_JOINT_AXES: tuple[tuple[str, ...], ...] = tuple(
    ("ry", "rz") if j == "thumb0" else ("rx", "ry", "rz") if j.endswith("1") else ("rz",)
    for j in HAND_JOINTS
)
# The 27 DoFs in MHR's joint order (the order decode returns), without the side prefix.
HAND_DOF_NAMES: tuple[str, ...] = tuple(
    f"{j}_{a}" for j, axes in zip(HAND_JOINTS, HAND_JOINT_AXES, strict=True) for a in axes
)
N_HAND_DOFS = len(HAND_DOF_NAMES)  # 27
N_HAND_BLOCK = 2 * N_HAND_DOFS  # 54

# Model-parameter index of each DoF above (formats.md §1.4, verified by fit on SAM 3D Body).
HAND_DOF_MODEL_INDEX_RIGHT: tuple[int, ...] = (
    93, 77, 88, 89, 90, 92, 76, 85, 86, 87, 94, 78, 82, 83, 84,
    91, 75, 79, 80, 81, 68, 69, 70, 71, 72, 73, 74,
)  # fmt: skip
HAND_DOF_MODEL_INDEX_LEFT: tuple[int, ...] = tuple(i + 27 for i in HAND_DOF_MODEL_INDEX_RIGHT)

# Anatomical ranges [rad] of the rig's DoFs, keyed by joint role. Signs (rig convention,
# same for both hands, which mirror each other): rz > 0 flexes toward the palm, ry > 0
# deviates toward the thumb (radial), rx twists about the bone.
_MCP = {"rx": (-0.35, 0.35), "ry": (-0.45, 0.45), "rz": (-0.60, 1.65)}
_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    **{f"{f}1": _MCP for f in ("pinky", "ring", "middle", "index")},
    **{f"{f}2": {"rz": (-0.15, 1.90)} for f in ("pinky", "ring", "middle", "index")},
    **{f"{f}3": {"rz": (-0.25, 1.45)} for f in ("pinky", "ring", "middle", "index")},
    "thumb0": {"ry": (-0.45, 0.45), "rz": (-0.45, 0.45)},
    "thumb1": {"rx": (-0.70, 0.70), "ry": (-0.80, 0.80), "rz": (-0.70, 0.90)},
    "thumb2": {"rz": (-0.35, 1.20)},
    "thumb3": {"rz": (-0.35, 1.45)},
}
HAND_DOF_LIMITS: np.ndarray = np.array(
    [_RANGES[j][a] for j, axes in zip(HAND_JOINTS, HAND_JOINT_AXES, strict=True) for a in axes]
)  # (27, 2) [rad] lower, upper

LIMIT_MARGIN = 0.1  # [rad] width of the soft saturation zone inside each limit
# The inverse of the saturation is cut at 3 margins past its start (x ≤ hi + 2m): a DoF
# within m·(1 − tanh 3) ≈ 0.5 mrad of a limit is encoded 0.5 mrad inside it, and raw
# angles stay where the Euler read-back is unique (|ry| < π/2, |r| < π).
SATURATION_CLIP = float(np.tanh(3.0))

# SAM 3D Body predicts a residual around this mean in the block space (formats.md §1.4;
# empirical exact fit, the official buffer is ``head_pose.hand_pose_mean``).
SAM3D_HAND_POSE_MEAN: np.ndarray = np.array([
    0.7489, 0.1962, 0.201, -0.1783, 0.7866, -0.0847, 0.2816, 0.8486, 0.17, 0.9398, 0.7778,
    0.3477, 0.0785, -0.3468, 0.782, -0.0099, 0.2976, 0.7674, 0.1308, 0.9622, 0.8055, 0.3301,
    0.1004, -0.3236, 0.811, -0.0729, 0.2609, 0.7963, 0.2241, 0.9419, 0.8405, 0.2686, 0.0709,
    -0.2694, 0.8443, 0.0106, 0.2662, 0.8257, 0.2003, 0.9545, 0.2239, 0.9902, 0.079, 0.9315,
    0.8539, 0.0753, 0.4593, 0.0301, 0.9534, -0.2507, 0.5221, 0.7729, -0.046, 0.9193,
])  # fmt: skip


def _layout() -> tuple[list[int], list[int], list[int], list[int]]:
    """Block and DoF positions of the 3-DoF joints and of the hinges."""
    block3: list[int] = []
    dof3: list[int] = []
    block1: list[int] = []
    dof1: list[int] = []
    b = d = 0
    for axes in HAND_JOINT_AXES:
        if len(axes) == 3:
            block3 += range(b, b + 6)
            dof3 += range(d, d + 3)
            b, d = b + 6, d + 3
        else:
            for _ in axes:
                block1 += [b, b + 1]
                dof1.append(d)
                b, d = b + 2, d + 1
    return block3, dof3, block1, dof1


_BLOCK3, _DOF3, _BLOCK1, _DOF1 = _layout()
# Inverse permutations: concatenating [3-DoF part, hinge part] then indexing with these
# restores the block / DoF order.
_BLOCK_PERM = np.argsort(np.array(_BLOCK3 + _BLOCK1))
_DOF_PERM = np.argsort(np.array(_DOF3 + _DOF1))


def kernel_layout() -> dict[str, np.ndarray | float]:
    """What a compiled decoder needs (:class:`~.rig.joint_angles.JointAngles`): the limits
    (27, 2) and margins (27,) [rad], the block and DoF starts of the 3-DoF joints
    (``block3``, ``dof3``) and of the hinges (``block1``, ``dof1``), and the 6-D norm
    floor ``eps``."""
    lo, hi = HAND_DOF_LIMITS[:, 0], HAND_DOF_LIMITS[:, 1]
    return {
        "limits": HAND_DOF_LIMITS,
        "margin": limit_margin(lo, hi),
        "block3": np.array(_BLOCK3[::6]),
        "dof3": np.array(_DOF3[::3]),
        "block1": np.array(_BLOCK1[::2]),
        "dof1": np.array(_DOF1),
        "eps": EPS_NORM,
    }


def _index(values: list[int] | np.ndarray, like: torch.Tensor) -> torch.Tensor:
    return torch.as_tensor(np.asarray(values), dtype=torch.long, device=like.device)


def block_to_euler(block: torch.Tensor) -> torch.Tensor:
    """(..., 27) raw Euler DoFs [rad] (no limits) from (..., 54) blocks, MHR joint order."""
    if block.shape[-1] != N_HAND_BLOCK:
        raise ValueError(f"hand block must have {N_HAND_BLOCK} values, got {block.shape[-1]}")
    six = block[..., _index(_BLOCK3, block)].unflatten(-1, (-1, 6))
    euler3 = matrix_to_euler_xyz(rotation_6d_to_matrix(six)).flatten(-2)
    sincos = block[..., _index(_BLOCK1, block)].unflatten(-1, (-1, 2))
    hinge = torch.atan2(sincos[..., 0], sincos[..., 1])
    return torch.cat([euler3, hinge], dim=-1)[..., _index(_DOF_PERM, block)]


def euler_to_block(euler: torch.Tensor) -> torch.Tensor:
    """(..., 54) canonical blocks (unit columns, unit sin/cos) from (..., 27) Euler DoFs."""
    if euler.shape[-1] != N_HAND_DOFS:
        raise ValueError(f"hand DoFs must have {N_HAND_DOFS} values, got {euler.shape[-1]}")
    e3 = euler[..., _index(_DOF3, euler)].unflatten(-1, (-1, 3))
    six = matrix_to_rotation_6d(euler_xyz_to_matrix(e3)).flatten(-2)
    e1 = euler[..., _index(_DOF1, euler)]
    sincos = torch.stack([torch.sin(e1), torch.cos(e1)], dim=-1).flatten(-2)
    return torch.cat([six, sincos], dim=-1)[..., _index(_BLOCK_PERM, euler)]


def limit_tensors(like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The DoF limits ``lo``, ``hi`` (27,) [rad] and their margins, in ``like``'s dtype."""
    lo, hi = (torch.as_tensor(HAND_DOF_LIMITS[:, i], dtype=like.dtype) for i in (0, 1))
    return lo, hi, limit_margin(lo, hi)


def limit_margin(lo: Any, hi: Any) -> Any:
    """Saturation width per DoF: :data:`LIMIT_MARGIN`, at most a quarter of the range
    (torch tensors or numpy arrays)."""
    return ((hi - lo) / 4.0).clip(max=LIMIT_MARGIN)


def soft_limit(
    x: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor, m: torch.Tensor
) -> torch.Tensor:
    """Map ℝ into [lo, hi]: identity on [lo+m, hi−m], ``hi − m + m·tanh((x − hi + m)/m)``
    above (and its mirror below). ``tanh'(0) = 1`` and ``tanh''(0) = 0``, so the map is C²
    at the junctions; both branches are finite everywhere, so ``where`` leaks no NaN
    gradient.
    """
    a, b = lo + m, hi - m
    y = torch.where(
        x > b,
        b + m * torch.tanh((x - b) / m),
        torch.where(x < a, a - m * torch.tanh((a - x) / m), x),
    )
    # b + m·tanh(·) can round one ulp past the limit; the clamp only acts there.
    return torch.minimum(torch.maximum(y, lo), hi)


def soft_limit_inverse(
    y: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor, m: torch.Tensor
) -> torch.Tensor:
    """Inverse of :func:`soft_limit`, cut at :data:`SATURATION_CLIP` (values at a limit map
    to ``limit + 2m``)."""
    r_hi = ((y - (hi - m)) / m).clamp(0.0, SATURATION_CLIP)
    r_lo = (((lo + m) - y) / m).clamp(0.0, SATURATION_CLIP)
    return y + m * (torch.atanh(r_hi) - r_hi) - m * (torch.atanh(r_lo) - r_lo)


def limit_dofs(euler: torch.Tensor) -> torch.Tensor:
    """(..., 27) DoFs inside :data:`HAND_DOF_LIMITS` from raw (..., 27) Euler angles."""
    return soft_limit(euler, *limit_tensors(euler))


def unlimit_dofs(dofs: torch.Tensor) -> torch.Tensor:
    """Raw Euler angles whose :func:`limit_dofs` is ``dofs`` (clipped into the limits)."""
    return soft_limit_inverse(dofs, *limit_tensors(dofs))


def decode(block: torch.Tensor) -> torch.Tensor:
    """(..., 27) limited finger DoFs [rad] from unconstrained (..., 54) blocks."""
    return limit_dofs(block_to_euler(block))


def encode(dofs: torch.Tensor) -> torch.Tensor:
    """(..., 54) canonical block with ``decode(encode(dofs)) == dofs`` for in-limit DoFs."""
    return euler_to_block(unlimit_dofs(dofs))


def sam3d_block(residual: np.ndarray | torch.Tensor) -> torch.Tensor:
    """SAM 3D Body ``hand_pose_params`` residuals (..., 54) → blocks (mean added).

    ``hand_pose_params`` (108,) is ``[left 54 | right 54]``; reshape to (..., 2, 54) first.
    """
    r = torch.as_tensor(residual)
    return r + torch.as_tensor(SAM3D_HAND_POSE_MEAN, dtype=r.dtype)
