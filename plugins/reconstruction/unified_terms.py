"""The landmark terms of the unified objective (eq. 4) as one compiled kernel.

``unified`` evaluates its objective about 130 times per sequence. Its landmark terms —
body and hand reprojection under a robust loss, the palm-normalised local hand, the
second differences of the arm landmarks, hand landmarks and camera increments — were
about 60 torch operations plus their backward each time, and those operations were
overhead, not arithmetic, at any sequence length. Here they are one loop over frames
compiled by numba (cached on disk after the first run) that returns the value and its
gradient with respect to the model's landmarks and the camera increments, and
:class:`LandmarkTerms` makes it one differentiable torch operation, so the objective is
still differentiated end to end through any :class:`HumanModel`. The expressions are
:mod:`.unified`'s (package docstring); ``tests/plugins/reconstruction/test_unified_terms.py``
checks value and gradient against them written as torch operations.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch

from retarget_framework.jit import jit
from retarget_framework.types import HAND_MCP, HAND_WRIST
from retarget_plugins.reconstruction.robust import rho

MIN_DEPTH_M = 0.05  # projection clamps depths below this [m]: a point at or behind the
# camera must not produce an infinite residual (the robust loss then caps it)
PALM_SCALE_EPS_M = 1e-4  # palm scale floor [m] of the eq. 3 normalisation
_MCP = np.array(HAND_MCP, dtype=np.int64)


class TermEvidence(NamedTuple):
    """The observations the terms compare with, float64 arrays (zero weight = absent)."""

    K: np.ndarray  # (3, 3) intrinsics [px]
    body_2d: np.ndarray  # (T, 7, 2) BODY_LANDMARKS rows [px]
    body_w: np.ndarray  # (T, 7)
    hand_2d: np.ndarray  # (T, 2, 21, 2) [px]
    hand_w: np.ndarray  # (T, 2, 21)
    local: np.ndarray  # (T, 2, 21, 3) palm-normalised observed local hand
    local_w: np.ndarray  # (T, 2)

    @classmethod
    def of(cls, evidence: Any) -> TermEvidence:
        """From anything with these fields (tensors or arrays), e.g. ``unified.Evidence``."""
        return cls(
            *(
                np.ascontiguousarray(np.asarray(getattr(evidence, f), dtype=np.float64))
                for f in cls._fields
            )
        )


class TermSettings(NamedTuple):
    """λ, σ and switches of the landmark terms (:class:`.configs.UnifiedWeights`,
    :class:`.configs.UnifiedScales`); ``hand_points`` 21 in the hand stage, 1 (the wrist)
    before it."""

    w_body: float
    w_hand_2d: float
    w_hand_3d: float
    w_temporal: float
    body_px: float
    hand_px: float
    local_3d: float
    accel_arm_m: float
    accel_hand_m: float
    accel_cam_m: float
    robust: int  # :data:`.robust.ROBUST_CODES`
    hand_points: int
    local_term: bool
    hand_temporal: bool


@jit
def _reprojection(
    p: Any, cam: Any, obs: Any, weight: float, fx: float, fy: float, cx: float, cy: float,
    inv_var: float, code: int, g: Any, g_cam: Any,
) -> float:  # fmt: skip
    """weight · ρ(|Π(p + cam) − obs|² / σ²); adds its gradient to g (3,) and g_cam (3,)."""
    x, y, z = p[0] + cam[0], p[1] + cam[1], p[2] + cam[2]
    clamped = z < MIN_DEPTH_M
    if clamped:
        z = MIN_DEPTH_M
    du = fx * x / z + cx - obs[0]
    dv = fy * y / z + cy - obs[1]
    value, slope = rho((du * du + dv * dv) * inv_var, code)
    k = weight * slope * 2.0 * inv_var
    gx, gy = k * du * fx / z, k * dv * fy / z
    gz = 0.0 if clamped else -(gx * x + gy * y) / z
    g[0] += gx
    g[1] += gy
    g[2] += gz
    g_cam[0] += gx
    g_cam[1] += gy
    g_cam[2] += gz
    return weight * value


@jit
def _second_difference(x: Any, g: Any, inv_var: float, t: int) -> float:
    """|x[t+1] − 2x[t] + x[t−1]|² / σ² over the last axis of x (T, ..., 3); adds its
    gradient to g."""
    total = 0.0
    for i in range(x.shape[-1]):
        r = x[t + 1, i] - 2.0 * x[t, i] + x[t - 1, i]
        total += r * r
        k = 2.0 * r * inv_var
        g[t + 1, i] += k
        g[t, i] -= 2.0 * k
        g[t - 1, i] += k
    return total * inv_var


@jit
def _terms(
    body: Any, hands: Any, cam: Any, K: Any,
    body_2d: Any, body_w: Any, hand_2d: Any, hand_w: Any, local: Any, local_w: Any,
    w_body: float, w_hand_2d: float, w_hand_3d: float, w_temporal: float,
    body_px: float, hand_px: float, local_3d: float,
    accel_arm_m: float, accel_hand_m: float, accel_cam_m: float,
    code: int, hand_points: int, local_term: bool, hand_temporal: bool, mcp: Any,
    g_body: Any, g_hands: Any, g_cam: Any,
) -> float:  # fmt: skip
    T = body.shape[0]
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    g_body[:] = 0.0
    g_hands[:] = 0.0
    g_cam[:] = 0.0
    total = 0.0
    ib, ih, il = 1.0 / body_px**2, 1.0 / hand_px**2, 1.0 / local_3d**2
    rel = np.empty((21, 3))
    g_rel = np.empty((21, 3))
    for t in range(T):
        if w_body > 0:
            for k in range(body.shape[1]):
                w = w_body * body_w[t, k]
                if w != 0.0:
                    total += _reprojection(
                        body[t, k], cam[t], body_2d[t, k], w, fx, fy, cx, cy, ib, code,
                        g_body[t, k], g_cam[t],
                    )  # fmt: skip
        for s in range(2):
            if w_hand_2d > 0:
                for k in range(hand_points):
                    w = w_hand_2d * hand_w[t, s, k]
                    if w != 0.0:
                        total += _reprojection(
                            hands[t, s, k], cam[t], hand_2d[t, s, k], w, fx, fy, cx, cy, ih,
                            code, g_hands[t, s, k], g_cam[t],
                        )  # fmt: skip
            w = w_hand_3d * local_w[t, s]
            if local_term and w_hand_3d > 0 and w != 0.0:
                # Eq. 3: wrist-centred landmarks over the palm scale (mean wrist-MCP length).
                scale = 0.0
                for k in range(21):
                    for i in range(3):
                        rel[k, i] = hands[t, s, k, i] - hands[t, s, HAND_WRIST, i]
                for m in mcp:
                    scale += np.sqrt(rel[m, 0] ** 2 + rel[m, 1] ** 2 + rel[m, 2] ** 2)
                scale /= mcp.shape[0]
                floored = scale < PALM_SCALE_EPS_M
                S = PALM_SCALE_EPS_M if floored else scale
                dot = 0.0  # Σ_k g_k · rel_k, for the scale's share of the gradient
                for k in range(21):
                    r2 = 0.0
                    for i in range(3):
                        e = rel[k, i] / S - local[t, s, k, i]
                        r2 += e * e
                        g_rel[k, i] = e  # provisional: the residual
                    value, slope = rho(r2 * il, code)
                    total += w * value
                    for i in range(3):
                        g_rel[k, i] *= w * slope * 2.0 * il / S  # ∂/∂rel through rel / S
                        dot += g_rel[k, i] * rel[k, i]
                if not floored:
                    for m in mcp:
                        n = np.sqrt(rel[m, 0] ** 2 + rel[m, 1] ** 2 + rel[m, 2] ** 2)
                        if n > 0:
                            for i in range(3):
                                g_rel[m, i] -= dot / S * rel[m, i] / (n * mcp.shape[0])
                for k in range(21):
                    for i in range(3):
                        g_hands[t, s, k, i] += g_rel[k, i]
                        g_hands[t, s, HAND_WRIST, i] -= g_rel[k, i]
    if w_temporal > 0 and T >= 3:
        # Second differences of the camera-frame landmarks (model + camera increment):
        # their gradient reaches the landmarks and, summed, the increments.
        temporal = 0.0
        ia, iah, iac = 1.0 / accel_arm_m**2, 1.0 / accel_hand_m**2, 1.0 / accel_cam_m**2
        x = np.empty((T, 3))
        gx = np.empty((T, 3))
        for k in range(1, body.shape[1]):  # the arm rows (not the neck)
            x[:] = body[:, k] + cam
            gx[:] = 0.0
            for t in range(1, T - 1):
                temporal += _second_difference(x, gx, ia, t)
            g_body[:, k] += w_temporal * gx
            g_cam += w_temporal * gx
        if hand_temporal:
            for s in range(2):
                for k in range(21):
                    x[:] = hands[:, s, k] + cam
                    gx[:] = 0.0
                    for t in range(1, T - 1):
                        temporal += _second_difference(x, gx, iah, t)
                    g_hands[:, s, k] += w_temporal * gx
                    g_cam += w_temporal * gx
        gx[:] = 0.0
        for t in range(1, T - 1):
            temporal += _second_difference(cam, gx, iac, t)
        g_cam += w_temporal * gx
        total += w_temporal * temporal
    return total


def landmark_terms(
    body: np.ndarray,
    hands: np.ndarray,
    cam: np.ndarray,
    evidence: TermEvidence,
    settings: TermSettings,
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Sum of the landmark terms (not divided by T) and its gradients with respect to the
    model's body (T, 7, 3), hands (T, 2, 21, 3) and the camera increments (T, 3) [m],
    computed in float64."""
    body, hands, cam = (np.ascontiguousarray(x, dtype=np.float64) for x in (body, hands, cam))
    g_body, g_hands, g_cam = np.empty_like(body), np.empty_like(hands), np.empty_like(cam)
    s = settings
    scalars = [float(v) for v in s[:10]]  # one compiled specialisation: floats, not ints
    switches = (int(s.robust), int(s.hand_points), bool(s.local_term), bool(s.hand_temporal))
    # One tuple: mypy cannot match splatted lists against the kernel's parameters.
    args: tuple[Any, ...] = (
        body, hands, cam, *evidence, *scalars, *switches, _MCP, g_body, g_hands, g_cam,
    )  # fmt: skip
    value = _terms(*args)
    return float(value), g_body, g_hands, g_cam


class LandmarkTerms(torch.autograd.Function):
    """``value = apply(body, hands, cam, evidence, settings)``: :func:`landmark_terms` as
    a differentiable torch operation (CPU, float64; gradients for the first three)."""

    @staticmethod
    def forward(
        ctx: Any,
        body: torch.Tensor,
        hands: torch.Tensor,
        cam: torch.Tensor,
        evidence: TermEvidence,
        settings: TermSettings,
    ) -> torch.Tensor:
        value, g_body, g_hands, g_cam = landmark_terms(
            body.detach().numpy(), hands.detach().numpy(), cam.detach().numpy(), evidence, settings
        )
        ctx.grads = tuple(torch.from_numpy(g).to(body.dtype) for g in (g_body, g_hands, g_cam))
        return torch.tensor(value, dtype=body.dtype)

    @staticmethod
    def backward(ctx: Any, g_value: torch.Tensor) -> tuple[Any, ...]:
        return (*(g_value * g for g in ctx.grads), None, None)
