"""The rig's input map as one compiled kernel, with its vector-Jacobian product: the
unconstrained ``arms`` (T, 2, 10) and ``hands`` (T, 2, 54) blocks to effective arm angles
and limited finger DoFs (:meth:`~.model.RigHumanModel.joint_angles`: the soft limits of
:func:`~retarget_plugins.human.hand_block.soft_limit` and the decoding of
:func:`~retarget_plugins.human.hand_block.decode`).

Compiled for the reason :mod:`.kinematics` is: the optimisers evaluate it on every
step, and as torch operations it was per-operation overhead. The backward is one reverse
sweep through each 6-D rotation's Gram-Schmidt (recomputed), so a forward without a
backward (a line-search trial, a no-grad evaluation) does not pay for it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from retarget_framework.jit import jit
from retarget_plugins.human.hand_block import N_HAND_DOFS


@jit
def _soft_limit(x: float, lo: float, hi: float, m: float) -> tuple[float, float]:
    """:func:`~.hand_block.soft_limit` of one value and its derivative."""
    a, b = lo + m, hi - m
    if x > b:
        th = np.tanh((x - b) / m)
        y, dy = b + m * th, 1.0 - th * th
    elif x < a:
        th = np.tanh((a - x) / m)
        y, dy = a - m * th, 1.0 - th * th
    else:
        y, dy = x, 1.0
    if y > hi:
        return hi, 0.0
    if y < lo:
        return lo, 0.0
    return y, dy


@jit
def _soft_limits(
    x: np.ndarray, lo: np.ndarray, hi: np.ndarray, m: np.ndarray, y: np.ndarray, dy: np.ndarray
) -> None:
    for n in range(x.shape[0]):
        for k in range(x.shape[1]):
            y[n, k], dy[n, k] = _soft_limit(x[n, k], lo[k], hi[k], m[k])


def soft_limits(
    x: np.ndarray, lo: np.ndarray, hi: np.ndarray, m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`~.hand_block.soft_limit` of x (..., K) with limits (K,) each, and its
    element-wise derivative, float64."""
    flat = np.ascontiguousarray(x, dtype=np.float64).reshape(-1, x.shape[-1])
    y, dy = np.empty_like(flat), np.empty_like(flat)
    lo, hi, m = (np.ascontiguousarray(v, dtype=np.float64) for v in (lo, hi, m))
    _soft_limits(flat, lo, hi, m, y, dy)
    return y.reshape(x.shape), dy.reshape(x.shape)


@jit
def _atan2_grad(a: float, b: float) -> tuple[float, float]:
    """(∂/∂a, ∂/∂b) of atan2(a, b)."""
    n = a * a + b * b
    return b / n, -a / n


@jit
def _cross3(a: Any, b: Any, out: Any) -> None:
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@jit
def _normalise(v: Any, out: Any, eps: float) -> float:
    """out = v / max(|v|, eps); returns the divisor."""
    n = max(np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]), eps)
    for i in range(3):
        out[i] = v[i] / n
    return n


@jit
def _normalise_vjp(u: Any, n: float, eps_hit: bool, g_u: Any, out: Any) -> None:
    """Gradient of v from that of u = v / |v| (u, n = |v| from the forward)."""
    if eps_hit:
        for i in range(3):
            out[i] = g_u[i] / n
        return
    dot = u[0] * g_u[0] + u[1] * g_u[1] + u[2] * g_u[2]
    for i in range(3):
        out[i] = (g_u[i] - u[i] * dot) / n


@jit
def _gram_schmidt(six: Any, eps: float, work: Any) -> tuple[float, float]:
    """Columns x, zn, y of the rotation of ``six`` (:func:`~.rotations.rotation_6d_to_matrix`)
    into ``work[0]``, ``work[2]``, ``work[3]`` (``work[1]``: z = x × a2 before its
    normalisation); returns the divisors of x and z."""
    x, z, zn, y = work[0], work[1], work[2], work[3]
    n1 = _normalise(six[0:3], x, eps)
    _cross3(x, six[3:6], z)
    nz = _normalise(z, zn, eps)
    _cross3(zn, x, y)
    return n1, nz


@jit
def _decode_rotation(six: Any, eps: float, work: Any) -> tuple[float, float, float]:
    """Raw XYZ Euler angles (``matrix_to_euler_xyz``) of the 6-D rotation ``six``."""
    _gram_schmidt(six, eps, work)
    x, zn, y = work[0], work[2], work[3]
    rho = np.sqrt(x[0] * x[0] + x[1] * x[1])
    return np.arctan2(y[2], zn[2]), np.arctan2(-x[2], rho), np.arctan2(x[1], x[0])


@jit
def _decode_rotation_vjp(
    six: Any, g_rx: float, g_ry: float, g_rz: float, eps: float, work: Any, out: Any
) -> None:
    """Gradient (6,) of ``six`` into ``out`` from those of its three angles (one reverse
    sweep through :func:`_decode_rotation`, recomputed); ``work`` is (9, 3) scratch."""
    n1, nz = _gram_schmidt(six, eps, work)
    x, zn, y = work[0], work[2], work[3]
    g_x, g_y, g_zn, g_z, tmp = work[4], work[5], work[6], work[7], work[8]
    g_x[:] = 0.0
    g_y[:] = 0.0
    g_zn[:] = 0.0
    ga, gb = _atan2_grad(y[2], zn[2])  # rx = atan2(y_z, zn_z)
    g_y[2], g_zn[2] = g_rx * ga, g_rx * gb
    rho = np.sqrt(x[0] * x[0] + x[1] * x[1])
    ga, gb = _atan2_grad(-x[2], rho)  # ry = atan2(-x_z, |x_xy|)
    g_x[2] = -g_ry * ga
    if rho > 0:
        g_x[0], g_x[1] = g_ry * gb * x[0] / rho, g_ry * gb * x[1] / rho
    ga, gb = _atan2_grad(x[1], x[0])  # rz = atan2(x_y, x_x)
    g_x[1] += g_rz * ga
    g_x[0] += g_rz * gb
    # y = zn × x
    _cross3(x, g_y, tmp)
    g_zn += tmp
    _cross3(g_y, zn, tmp)
    g_x += tmp
    # zn = z / |z|; z = x × a2; x = a1 / |a1|
    _normalise_vjp(zn, nz, nz == eps, g_zn, g_z)
    _cross3(six[3:6], g_z, tmp)
    g_x += tmp
    _cross3(g_z, x, out[3:6])
    _normalise_vjp(x, n1, n1 == eps, g_x, out[0:3])


@jit
def _joint_angles(
    arms: Any, blocks: Any, arm_lo: Any, arm_hi: Any, arm_m: Any,
    dof_lo: Any, dof_hi: Any, dof_m: Any,
    block3: Any, dof3: Any, block1: Any, dof1: Any, eps: float,
    q: Any, d: Any, dq: Any, dd: Any,
) -> None:  # fmt: skip
    """Effective arm angles q (T, 2, 10) and limited DoFs d (T, 2, 27), with the soft
    limits' derivatives dq and dd."""
    work = np.empty((9, 3))
    for t in range(arms.shape[0]):
        for s in range(2):
            for j in range(arms.shape[2]):
                q[t, s, j], dq[t, s, j] = _soft_limit(arms[t, s, j], arm_lo[j], arm_hi[j], arm_m[j])
            b = blocks[t, s]
            for j in range(block3.shape[0]):
                raw = _decode_rotation(b[block3[j] : block3[j] + 6], eps, work)
                for k in range(3):
                    i = dof3[j] + k
                    d[t, s, i], dd[t, s, i] = _soft_limit(raw[k], dof_lo[i], dof_hi[i], dof_m[i])
            for j in range(block1.shape[0]):
                i = dof1[j]
                raw1 = np.arctan2(b[block1[j]], b[block1[j] + 1])
                d[t, s, i], dd[t, s, i] = _soft_limit(raw1, dof_lo[i], dof_hi[i], dof_m[i])


@jit
def _joint_angles_vjp(
    g_q: Any, g_d: Any, blocks: Any, dq: Any, dd: Any,
    block3: Any, dof3: Any, block1: Any, dof1: Any, eps: float, g_arms: Any, g_blocks: Any,
) -> None:  # fmt: skip
    work = np.empty((9, 3))
    for t in range(g_q.shape[0]):
        for s in range(2):
            for j in range(g_q.shape[2]):
                g_arms[t, s, j] = g_q[t, s, j] * dq[t, s, j]
            b, g, slope = blocks[t, s], g_d[t, s], dd[t, s]
            for j in range(block3.shape[0]):
                i = dof3[j]
                _decode_rotation_vjp(
                    b[block3[j] : block3[j] + 6],
                    g[i] * slope[i], g[i + 1] * slope[i + 1], g[i + 2] * slope[i + 2],
                    eps, work, g_blocks[t, s, block3[j] : block3[j] + 6],
                )  # fmt: skip
            for j in range(block1.shape[0]):
                i, k = dof1[j], block1[j]
                ga, gb = _atan2_grad(b[k], b[k + 1])
                g_blocks[t, s, k] = g[i] * slope[i] * ga
                g_blocks[t, s, k + 1] = g[i] * slope[i] * gb


class JointAngles:
    """The rig's input map (``arms`` (T, 2, 10), ``hands`` (T, 2, 54) blocks) → effective
    arm angles and limited finger DoFs, :meth:`RigHumanModel.joint_angles`'s, compiled."""

    def __init__(
        self, arm_limits: np.ndarray, arm_margin: np.ndarray, layout: dict[str, Any]
    ) -> None:
        """``arm_limits`` (10, 2), ``arm_margin`` (10,) [rad]; ``layout`` from
        :mod:`.hand_block`: ``limits`` (27, 2), ``margin`` (27,), the block and DoF starts
        of its 3-DoF joints (``block3``, ``dof3``) and hinges (``block1``, ``dof1``), and
        ``eps`` (the Gram-Schmidt norm floor)."""
        f = np.ascontiguousarray
        self._limits = (
            f(arm_limits[:, 0]), f(arm_limits[:, 1]), f(arm_margin),
            f(layout["limits"][:, 0]), f(layout["limits"][:, 1]), f(layout["margin"]),
        )  # fmt: skip
        self._layout = tuple(
            np.ascontiguousarray(layout[k], dtype=np.int64)
            for k in ("block3", "dof3", "block1", "dof1")
        )
        self._eps = float(layout["eps"])

    def forward(self, arms: np.ndarray, blocks: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple]:
        arms = np.ascontiguousarray(arms, dtype=np.float64)
        blocks = np.ascontiguousarray(blocks, dtype=np.float64)
        q, dq = np.empty_like(arms), np.empty_like(arms)
        d = np.empty((arms.shape[0], 2, N_HAND_DOFS))
        dd = np.empty_like(d)
        # One tuple: mypy cannot match splatted tuples against the kernel's parameters.
        args: tuple[Any, ...] = (
            arms, blocks, *self._limits, *self._layout, self._eps, q, d, dq, dd,
        )  # fmt: skip
        _joint_angles(*args)
        return q, d, (blocks, dq, dd)

    def vjp(self, tape: tuple, g_q: np.ndarray, g_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        blocks, dq, dd = tape
        g_arms = np.empty_like(dq)
        g_blocks = np.empty_like(blocks)
        g_q, g_d = (np.ascontiguousarray(g, dtype=np.float64) for g in (g_q, g_d))
        args: tuple[Any, ...] = (
            g_q, g_d, blocks, dq, dd, *self._layout, self._eps, g_arms, g_blocks,
        )  # fmt: skip
        _joint_angles_vjp(*args)  # one tuple, as in forward
        return g_arms, g_blocks


class JointAnglesFunction(torch.autograd.Function):
    """``(q, d) = apply(joint_angles, arms, hands)``: :class:`JointAngles` as a
    differentiable torch operation (CPU; computed in float64, returned in the input dtype)."""

    @staticmethod
    def forward(
        ctx: Any, joint_angles: JointAngles, arms: torch.Tensor, hands: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        q, d, tape = joint_angles.forward(arms.detach().numpy(), hands.detach().numpy())
        ctx.joint_angles, ctx.tape, ctx.dtypes = joint_angles, tape, (arms.dtype, hands.dtype)
        return torch.from_numpy(q).to(arms.dtype), torch.from_numpy(d).to(hands.dtype)

    @staticmethod
    def backward(ctx: Any, g_q: torch.Tensor, g_d: torch.Tensor) -> tuple[Any, ...]:
        g_arms, g_blocks = ctx.joint_angles.vjp(ctx.tape, g_q.numpy(), g_d.numpy())
        return (
            None,
            torch.from_numpy(g_arms).to(ctx.dtypes[0]),
            torch.from_numpy(g_blocks).to(ctx.dtypes[1]),
        )
