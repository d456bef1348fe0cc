"""The rig's landmarks as one compiled kernel, with the closed-form vector-Jacobian product.

Why not torch autograd: the unified reconstruction's L-BFGS and the fit's polish evaluate
the rig on every step, and as batched torch operations with autograd one forward +
backward is per-operation dispatch and graph bookkeeping, not arithmetic, whatever the
number of frames (a vectorised numpy version was still slow);
``benchmarks/rig_kinematics.py`` measures both ways and counts the evaluations. Here the
chain is a loop over frames and sides compiled by numba (cached on disk after the first
run), and its gradient is the closed form of a kinematic tree rather than a recorded
graph: a revolute joint with world axis ω at pivot o moves every descendant point p by
ω × (p − o) per radian, so the gradient of a scalar L with respect to its angle θ is

    ∂L/∂θ = Σ_{p ∈ desc} g_p · (ω × (p − o)) = ω · (M − o × G),
    G = Σ_{p ∈ desc} g_p,   M = Σ_{p ∈ desc} p × g_p,

with g_p = ∂L/∂p. The forward pass records, per frame and side, every point (shoulder,
elbow, wrist and the 21 hand landmarks, canonical torso axes) and every DoF's world
axis; the backward pass needs nothing else (:data:`DOF_PIVOT`, :data:`DOF_DESCENDANTS`).
An Euler joint ``R = P·Rz(rz)·Ry(ry)·Rx(rx)`` is three elementary joints at one pivot,
with world axes ``P ẑ``, ``P·Rz ŷ`` and ``R x̂``.

Frames, conventions and the chain are :mod:`.chain`'s (its torch ``arm_chain`` and
``hand_points`` are the readable reference this kernel is tested against): both sides use
the canonical (left) chain in torso coordinates, the right side mirrored
(``SIDE_MIRROR``) before the root transform into the camera.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from retarget_framework.jit import jit
from retarget_framework.types import (
    HAND_INDEX,
    HAND_LITTLE,
    HAND_MIDDLE,
    HAND_RING,
    HAND_THUMB,
    N_HAND_LANDMARKS,
)
from retarget_plugins.human.hand_block import N_HAND_DOFS

N_ARM_DOFS = 10  # chain.ARM_DOF_NAMES
N_DOFS = N_ARM_DOFS + N_HAND_DOFS  # arm angles, then the hand's (offset N_ARM_DOFS)
# Kinematic points per frame and side: shoulder, elbow, wrist, then hand landmark k at 3 + k.
SHOULDER, ELBOW, WRIST, HAND0 = 0, 1, 2, 3
N_POINTS = HAND0 + N_HAND_LANDMARKS
NECK = -1  # pivot of the clavicle: the torso origin
# First DoF (27-vector) of each long finger's MCP in OpenPose order (index, middle, ring,
# little; MHR orders pinky, ring, middle, index, 5 DoFs each), and of thumb0 (ry, rz),
# thumb1 (3-DoF), thumb2 and thumb3 (hinges). The rig's torch chain uses the same.
FINGER_DOF0 = (15, 10, 5, 0)
THUMB_DOFS = (20, 22, 25, 26)
# Chains of the hand: the four long fingers, then the thumb after thumb0. Per chain: the
# DoFs of its 3-DoF base joint (rx, ry, rz) and of its two hinges.
CHAIN_EULER_DOFS: np.ndarray = np.array(
    [[b, b + 1, b + 2] for b in FINGER_DOF0] + [[THUMB_DOFS[1] + k for k in range(3)]]
)
CHAIN_HINGE_DOFS: np.ndarray = np.array(
    [[b + 3, b + 4] for b in FINGER_DOF0] + [[THUMB_DOFS[2], THUMB_DOFS[3]]]
)
THUMB0_DOFS = (THUMB_DOFS[0], THUMB_DOFS[0] + 1)  # thumb0 (ry, rz); its rx is fixed at 0
# The landmarks of each chain's four points: base joint, two hinges, tip.
CHAIN_LANDMARKS: np.ndarray = np.array(
    [HAND_INDEX, HAND_MIDDLE, HAND_RING, HAND_LITTLE, HAND_THUMB]
)


def _tree() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each DoF's pivot point and descendant points (CSR: offsets (N_DOFS + 1,), indices)."""
    pivot = np.empty(N_DOFS, dtype=np.int64)
    desc: list[list[int]] = [[] for _ in range(N_DOFS)]
    hand = list(range(HAND0, N_POINTS))
    for j in range(3):
        pivot[j], desc[j] = NECK, list(range(N_POINTS))
        pivot[3 + j], desc[3 + j] = SHOULDER, [ELBOW, WRIST, *hand]
        pivot[7 + j], desc[7 + j] = WRIST, hand
    pivot[6], desc[6] = ELBOW, [WRIST, *hand]
    for chain, (euler, hinges) in enumerate(zip(CHAIN_EULER_DOFS, CHAIN_HINGE_DOFS, strict=True)):
        pts = [HAND0 + int(k) for k in CHAIN_LANDMARKS[chain]]
        for dof in euler:
            pivot[N_ARM_DOFS + dof], desc[N_ARM_DOFS + dof] = pts[0], pts[1:]
        for k, dof in enumerate(hinges):
            pivot[N_ARM_DOFS + dof], desc[N_ARM_DOFS + dof] = pts[k + 1], pts[k + 2 :]
    for dof in THUMB0_DOFS:
        pivot[N_ARM_DOFS + dof] = WRIST
        desc[N_ARM_DOFS + dof] = [HAND0 + int(k) for k in HAND_THUMB]
    offsets = np.cumsum([0, *(len(d) for d in desc)]).astype(np.int64)
    return pivot, offsets, np.array([k for d in desc for k in d], dtype=np.int64)


DOF_PIVOT, DOF_OFFSETS, DOF_DESCENDANTS = _tree()


@jit
def _euler(P: Any, a0: float, a1: float, a2: float, R: Any, axes: Any) -> None:
    """``R = P·Rz(a2)·Ry(a1)·Rx(a0)`` (3, 3) and the world axes of a0, a1, a2 (rows)."""
    cx, cy, cz = np.cos(a0), np.cos(a1), np.cos(a2)
    sx, sy, sz = np.sin(a0), np.sin(a1), np.sin(a2)
    e00, e01, e02 = cy * cz, sx * sy * cz - cx * sz, cx * sy * cz + sx * sz
    e10, e11, e12 = cy * sz, sx * sy * sz + cx * cz, cx * sy * sz - sx * cz
    e20, e21, e22 = -sy, sx * cy, cx * cy
    for i in range(3):
        p0, p1, p2 = P[i, 0], P[i, 1], P[i, 2]
        R[i, 0] = p0 * e00 + p1 * e10 + p2 * e20
        R[i, 1] = p0 * e01 + p1 * e11 + p2 * e21
        R[i, 2] = p0 * e02 + p1 * e12 + p2 * e22
        axes[0, i] = R[i, 0]
        axes[1, i] = -sz * p0 + cz * p1
        axes[2, i] = p2


@jit
def _matmul(A: Any, B: Any, C: Any) -> None:
    for i in range(3):
        for j in range(3):
            C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@jit
def _turn_z(R: Any, angle: float, out: Any) -> None:
    """``out = R·Rz(angle)``."""
    c, s = np.cos(angle), np.sin(angle)
    for i in range(3):
        x, y = R[i, 0], R[i, 1]
        out[i, 0] = c * x + s * y
        out[i, 1] = c * y - s * x
        out[i, 2] = R[i, 2]


@jit
def _turn_x(R: Any, angle: float, out: Any) -> None:
    """``out = R·Rx(angle)``."""
    c, s = np.cos(angle), np.sin(angle)
    for i in range(3):
        y, z = R[i, 1], R[i, 2]
        out[i, 0] = R[i, 0]
        out[i, 1] = c * y + s * z
        out[i, 2] = c * z - s * y


@jit
def _turn_y(R: Any, angle: float, out: Any) -> None:
    """``out = R·Ry(angle)``."""
    c, s = np.cos(angle), np.sin(angle)
    for i in range(3):
        x, z = R[i, 0], R[i, 2]
        out[i, 0] = c * x - s * z
        out[i, 1] = R[i, 1]
        out[i, 2] = s * x + c * z


@jit
def _step(p: Any, R: Any, length: float, out: Any) -> None:
    """``out = p + length · R[:, 0]`` (the next point along a bone)."""
    for i in range(3):
        out[i] = p[i] + length * R[i, 0]


@jit
def _forward(
    q: Any, d: Any, root_R: Any, root_t: Any,
    clavicle: Any, upper_arm: Any, forearm: Any, uparm_rest: Any, finger_rest: Any,
    thumb0_rest: Any, thumb01: Any, thumb_cmc: Any, finger_mcp: Any, lengths: Any, side: Any,
    chain_euler: Any, chain_hinge: Any, chain_landmarks: Any,
    body: Any, hands: Any, pts: Any, axes: Any,
) -> None:  # fmt: skip
    """Fill body (T, 7, 3), hands (T, 2, 21, 3) [camera m], and the tape: pts (T, 2, 24, 3)
    [canonical torso m] and axes (T, 2, 37, 3) (see the module docstring)."""
    T = q.shape[0]
    eye = np.eye(3, dtype=q.dtype)
    Ra = np.empty((3, 3), dtype=q.dtype)
    Rb = np.empty((3, 3), dtype=q.dtype)
    Rc = np.empty((3, 3), dtype=q.dtype)
    Rh = np.empty((3, 3), dtype=q.dtype)
    Rt0 = np.empty((3, 3), dtype=q.dtype)
    ax = np.empty((3, 3), dtype=q.dtype)
    base = np.empty(3, dtype=q.dtype)
    for t in range(T):
        for s in range(2):
            P, A, g = pts[t, s], axes[t, s], q[t, s]
            # Clavicle about the neck, shoulder, elbow, wrist (canonical torso axes).
            _euler(eye, g[0], g[1], g[2], Ra, A[0:3])
            for i in range(3):
                P[SHOULDER, i] = (
                    Ra[i, 0] * clavicle[s, 0]
                    + Ra[i, 1] * clavicle[s, 1]
                    + Ra[i, 2] * clavicle[s, 2]
                )
            _matmul(Ra, uparm_rest, Rb)
            _euler(Rb, g[3], g[4], g[5], Ra, A[3:6])  # Ra: upper arm
            _step(P[SHOULDER], Ra, upper_arm[s], P[ELBOW])
            A[6, :] = Ra[:, 2]
            _turn_z(Ra, g[6], Rb)  # Rb: forearm
            _step(P[ELBOW], Rb, forearm[s], P[WRIST])
            # hand = forearm · Rx(q7) · Rz(q9) · Ry(q8)
            A[7, :] = Rb[:, 0]
            _turn_x(Rb, g[7], Rc)
            A[9, :] = Rc[:, 2]
            _turn_z(Rc, g[9], Ra)
            A[8, :] = Ra[:, 1]
            _turn_y(Ra, g[8], Rh)
            # Hand, in torso axes: landmark = wrist + R_hand · (hand-frame point).
            h = d[t, s]
            HA = A[N_ARM_DOFS:]
            P[HAND0, :] = P[WRIST, :]
            _matmul(Rh, thumb0_rest[s], Rb)
            _euler(Rb, 0.0, h[20], h[21], Rt0, ax)
            HA[20, :] = ax[1]
            HA[21, :] = ax[2]
            for c in range(5):
                if c < 4:
                    _matmul(Rh, finger_rest, Rb)
                    for i in range(3):
                        base[i] = P[WRIST, i] + (
                            Rh[i, 0] * finger_mcp[s, c, 0]
                            + Rh[i, 1] * finger_mcp[s, c, 1]
                            + Rh[i, 2] * finger_mcp[s, c, 2]
                        )
                else:
                    _matmul(Rt0, thumb01[s], Rb)
                    for i in range(3):
                        base[i] = P[WRIST, i] + thumb_cmc[s] * Rt0[i, 0]
                e0, e1, e2 = chain_euler[c, 0], chain_euler[c, 1], chain_euler[c, 2]
                _euler(Rb, h[e0], h[e1], h[e2], Ra, ax)
                HA[e0, :] = ax[0]
                HA[e1, :] = ax[1]
                HA[e2, :] = ax[2]
                HA[chain_hinge[c, 0], :] = Ra[:, 2]
                HA[chain_hinge[c, 1], :] = Ra[:, 2]
                k0, k1 = HAND0 + chain_landmarks[c, 0], HAND0 + chain_landmarks[c, 1]
                k2, k3 = HAND0 + chain_landmarks[c, 2], HAND0 + chain_landmarks[c, 3]
                P[k0, :] = base
                _step(P[k0], Ra, lengths[s, c, 0], P[k1])
                _turn_z(Ra, h[chain_hinge[c, 0]], Rb)
                _step(P[k1], Rb, lengths[s, c, 1], P[k2])
                _turn_z(Rb, h[chain_hinge[c, 1]], Ra)
                _step(P[k2], Ra, lengths[s, c, 2], P[k3])
            # Mirror and into the camera: x_cam = R (side ⊙ x) + t.
            for k in range(N_POINTS):
                x0, x1, x2 = side[s, 0] * P[k, 0], side[s, 1] * P[k, 1], side[s, 2] * P[k, 2]
                for i in range(3):
                    v = (
                        root_R[t, i, 0] * x0
                        + root_R[t, i, 1] * x1
                        + root_R[t, i, 2] * x2
                        + root_t[t, i]
                    )
                    if k < HAND0:
                        body[t, 1 + 2 * k + s, i] = v
                    else:
                        hands[t, s, k - HAND0, i] = v
        body[t, 0, :] = root_t[t]


@jit
def _vjp(
    g_body: Any, g_hands: Any, root_R: Any, side: Any, pts: Any, axes: Any,
    pivot: Any, offsets: Any, descendants: Any,
    g_q: Any, g_d: Any, g_R: Any, g_t: Any,
) -> None:  # fmt: skip
    """Fill g_q (T, 2, 10), g_d (T, 2, 27), g_R (T, 3, 3), g_t (T, 3) from the camera-frame
    gradients of body (T, 7, 3) and hands (T, 2, 21, 3) and the forward's tape."""
    T = g_body.shape[0]
    gc = np.empty((N_POINTS, 3), dtype=g_body.dtype)  # gradient per point, canonical axes
    pg = np.empty((N_POINTS, 3), dtype=g_body.dtype)  # p × g per point
    for t in range(T):
        g_R[t, :, :] = 0.0
        g_t[t, :] = g_body[t, 0]
        for s in range(2):
            P = pts[t, s]
            for k in range(N_POINTS):
                gcam = g_body[t, 1 + 2 * k + s] if k < HAND0 else g_hands[t, s, k - HAND0]
                for i in range(3):
                    g_t[t, i] += gcam[i]
                    for j in range(3):
                        g_R[t, i, j] += gcam[i] * side[s, j] * P[k, j]
                for j in range(3):
                    gc[k, j] = side[s, j] * (
                        root_R[t, 0, j] * gcam[0]
                        + root_R[t, 1, j] * gcam[1]
                        + root_R[t, 2, j] * gcam[2]
                    )
                pg[k, 0] = P[k, 1] * gc[k, 2] - P[k, 2] * gc[k, 1]
                pg[k, 1] = P[k, 2] * gc[k, 0] - P[k, 0] * gc[k, 2]
                pg[k, 2] = P[k, 0] * gc[k, 1] - P[k, 1] * gc[k, 0]
            for j in range(N_DOFS):
                G0 = G1 = G2 = M0 = M1 = M2 = 0.0
                for n in range(offsets[j], offsets[j + 1]):
                    k = descendants[n]
                    G0 += gc[k, 0]
                    G1 += gc[k, 1]
                    G2 += gc[k, 2]
                    M0 += pg[k, 0]
                    M1 += pg[k, 1]
                    M2 += pg[k, 2]
                if pivot[j] >= 0:
                    o = P[pivot[j]]
                    M0 -= o[1] * G2 - o[2] * G1
                    M1 -= o[2] * G0 - o[0] * G2
                    M2 -= o[0] * G1 - o[1] * G0
                w = axes[t, s, j]
                value = w[0] * M0 + w[1] * M1 + w[2] * M2
                if j < N_ARM_DOFS:
                    g_q[t, s, j] = value
                else:
                    g_d[t, s, j - N_ARM_DOFS] = value


class RigKinematics:
    """The kernel's constants for one :class:`~.shape.RigShape` (lengths scaled).

    ``rest`` holds the rig's fixed frames: ``side`` (2, 3) mirror signs, ``uparm_rest``
    and ``finger_rest`` (3, 3), ``thumb0_rest`` and ``thumb01`` (2, 3, 3).
    """

    def __init__(self, shape: Any, rest: dict[str, np.ndarray]) -> None:
        sc = float(shape.scale)
        side = np.asarray(rest["side"], dtype=np.float64)
        self._constants = {
            "clavicle": sc * shape.clavicle * side,  # (2, 3) canonical
            "upper_arm": sc * shape.upper_arm,  # (2,)
            "forearm": sc * shape.forearm,
            "uparm_rest": rest["uparm_rest"],
            "finger_rest": rest["finger_rest"],
            "thumb0_rest": rest["thumb0_rest"],
            "thumb01": rest["thumb01"],
            "thumb_cmc": sc * np.linalg.norm(shape.thumb_cmc, axis=-1),  # (2,)
            "finger_mcp": sc * shape.finger_mcp,  # (2, 4, 3)
            # (2, 5, 3) segment lengths of each chain: the phalanges, then the thumb's.
            "lengths": sc
            * np.concatenate([shape.finger_phalanges, shape.thumb_segments[:, None]], 1),
            "side": side,
        }
        self._typed: dict[np.dtype, tuple[np.ndarray, ...]] = {}

    def _c(self, dtype: np.dtype) -> tuple[np.ndarray, ...]:
        if dtype not in self._typed:
            self._typed[dtype] = tuple(
                np.ascontiguousarray(v, dtype=dtype) for v in self._constants.values()
            )
        return self._typed[dtype]

    def landmarks(
        self, q: np.ndarray, d: np.ndarray, root_rotation: np.ndarray, root_translation: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
        """Camera-frame body (T, 7, 3) and hands (T, 2, 21, 3) [m], and the tape.

        ``q`` (T, 2, 10) effective arm angles, ``d`` (T, 2, 27) limited finger DoFs [rad],
        ``root_rotation`` (T, 3, 3) torso axes in camera coordinates, ``root_translation``
        (T, 3) the neck [m], one float dtype. Body rows: neck, then left/right shoulder,
        elbow, wrist (``BODY_LANDMARKS``).
        """
        q, d, R, t = (np.ascontiguousarray(x) for x in (q, d, root_rotation, root_translation))
        T, dtype = q.shape[0], q.dtype
        body = np.empty((T, 7, 3), dtype=dtype)
        hands = np.empty((T, 2, N_HAND_LANDMARKS, 3), dtype=dtype)
        pts = np.empty((T, 2, N_POINTS, 3), dtype=dtype)
        axes = np.empty((T, 2, N_DOFS, 3), dtype=dtype)
        args: tuple[Any, ...] = (  # one tuple: mypy cannot match splats to the parameters
            q, d, R, t, *self._c(dtype), CHAIN_EULER_DOFS, CHAIN_HINGE_DOFS, CHAIN_LANDMARKS,
            body, hands, pts, axes,
        )  # fmt: skip
        _forward(*args)
        return body, hands, (pts, axes)

    def landmarks_vjp(
        self,
        tape: tuple[np.ndarray, np.ndarray],
        root_rotation: np.ndarray,
        g_body: np.ndarray,
        g_hands: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Gradients with respect to (q, d, root_rotation, root_translation) of a scalar
        whose gradients with respect to the camera-frame body and hands are ``g_body``
        (T, 7, 3) and ``g_hands`` (T, 2, 21, 3)."""
        pts, axes = tape
        T, dtype = pts.shape[0], pts.dtype
        g_q = np.empty((T, 2, N_ARM_DOFS), dtype=dtype)
        g_d = np.empty((T, 2, N_HAND_DOFS), dtype=dtype)
        g_R = np.empty((T, 3, 3), dtype=dtype)
        g_t = np.empty((T, 3), dtype=dtype)
        side = self._c(dtype)[-1]
        _vjp(
            np.ascontiguousarray(g_body, dtype=dtype), np.ascontiguousarray(g_hands, dtype=dtype),
            np.ascontiguousarray(root_rotation, dtype=dtype), side, pts, axes,
            DOF_PIVOT, DOF_OFFSETS, DOF_DESCENDANTS, g_q, g_d, g_R, g_t,
        )  # fmt: skip
        return g_q, g_d, g_R, g_t


class RigLandmarksFunction(torch.autograd.Function):
    """``(body, hands) = apply(kinematics, q, d, root_rotation, root_translation)``:
    :meth:`RigKinematics.landmarks` as a differentiable torch operation on CPU tensors
    of one float dtype (backward: :meth:`RigKinematics.landmarks_vjp`)."""

    @staticmethod
    def forward(
        ctx: Any,
        kinematics: RigKinematics,
        q: torch.Tensor,
        d: torch.Tensor,
        root_rotation: torch.Tensor,
        root_translation: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        R = root_rotation.detach().numpy()
        body, hands, tape = kinematics.landmarks(
            q.detach().numpy(), d.detach().numpy(), R, root_translation.detach().numpy()
        )
        ctx.kinematics, ctx.tape, ctx.root_rotation = kinematics, tape, R
        return torch.from_numpy(body), torch.from_numpy(hands)

    @staticmethod
    def backward(ctx: Any, g_body: torch.Tensor, g_hands: torch.Tensor) -> tuple[Any, ...]:
        grads = ctx.kinematics.landmarks_vjp(
            ctx.tape, ctx.root_rotation, g_body.numpy(), g_hands.numpy()
        )
        return (None, *(torch.from_numpy(g) for g in grads))
