"""The evidence of a sequence's observations: its tensors and weights, the frame-wise 3D
body term, and the helpers on landmarks the objective shares (eq. 3's local hand, the
smoothed root, second differences)."""

from __future__ import annotations

from typing import NamedTuple, TypeVar

import numpy as np
import torch

from retarget_framework.rotations import smooth_rotations
from retarget_framework.stages.human_model import BODY_LANDMARKS
from retarget_framework.temporal import gaussian_smooth_valid
from retarget_framework.types import BODY_KEYPOINTS, HAND_MCP, HAND_WRIST, Observations
from retarget_plugins.reconstruction.robust import ROBUST_CODES, rho_array
from retarget_plugins.reconstruction.unified_terms import PALM_SCALE_EPS_M

ArrayOrTensor = TypeVar("ArrayOrTensor", np.ndarray, torch.Tensor)
# Model rows of BODY_LANDMARKS -> the observers' BODY_KEYPOINTS columns.
_BODY_OBS = tuple(BODY_KEYPOINTS.index(name) for name in BODY_LANDMARKS)
ARM_ROWS = tuple(range(1, len(BODY_LANDMARKS)))  # shoulders, elbows, wrists (not the neck)


class Evidence(NamedTuple):
    """Observations as tensors; missing entries have zero weight (and zero values)."""

    K: torch.Tensor  # (3, 3) intrinsics [px]
    body_2d: torch.Tensor  # (T, 7, 2) BODY_LANDMARKS rows [px]
    body_w: torch.Tensor  # (T, 7) confidence × validity
    hand_2d: torch.Tensor  # (T, 2, 21, 2) [px]
    hand_w: torch.Tensor  # (T, 2, 21)
    local: torch.Tensor  # (T, 2, 21, 3) palm-normalised observed local hand
    local_w: torch.Tensor  # (T, 2)
    hand_conf: np.ndarray  # (T, 2) per-frame hand-tracker confidence
    body_3d: np.ndarray  # (T, 6, 3) frame-wise 3D arm landmarks minus its neck [m]
    body_3d_w: np.ndarray  # (T, 6) confidence × validity of each (its neck's included)


def _finite_or_zero(x: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(x), x, 0.0)


def normalise_local(hands: torch.Tensor) -> torch.Tensor:
    """Eq. 3: wrist-centred hand landmarks (..., 21, 3) divided by the palm scale."""
    local = hands - hands[..., HAND_WRIST : HAND_WRIST + 1, :]
    scale = torch.linalg.vector_norm(local[..., list(HAND_MCP), :], dim=-1).mean(-1)
    return local / scale.clamp_min(PALM_SCALE_EPS_M)[..., None, None]


def smooth_root(init: dict[str, torch.Tensor], sigma_frames: float) -> dict[str, torch.Tensor]:
    """``init`` with ``root_rotation`` (T, 3, 3) and ``root_translation`` (T, 3) smoothed
    by a Gaussian of ``sigma_frames`` along time (see ``root_smoothing_frames``).

    Rotations by :func:`~retarget_framework.rotations.smooth_rotations` (the chordal
    mean within the kernel), translations by the same normalised convolution. Non-finite
    frames do not contribute and stay as they are; other entries of ``init`` are
    returned unchanged.
    """
    if sigma_frames <= 0 or "root_rotation" not in init:
        return init
    out = dict(init)
    for key in ("root_rotation", "root_translation"):
        if key not in init:
            continue
        value = init[key].detach()
        x = value.numpy()
        ok = np.all(np.isfinite(x.reshape(x.shape[0], -1)), axis=1)
        if ok.sum() < 3:
            continue
        if key == "root_rotation":
            smooth = smooth_rotations(x, sigma_frames, ok)
        else:
            smooth = gaussian_smooth_valid(x, sigma_frames, ok)
        out[key] = torch.as_tensor(smooth, dtype=value.dtype)
    return out


def second_difference(x: ArrayOrTensor) -> ArrayOrTensor:
    """(T−2, ...) P_{t+1} − 2 P_t + P_{t−1} along the first axis."""
    return x[2:] - 2.0 * x[1:-1] + x[:-2]


def evidence(obs: Observations, dtype: torch.dtype) -> Evidence:
    """The observations' tensors and weights (zero where absent, invalid or non-finite)."""
    T = obs.frames
    valid = obs.valid.astype(np.float64)

    def t(a: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(np.asarray(a, dtype=np.float64), dtype=dtype)

    if obs.body_2d is not None:
        b2 = obs.body_2d[:, list(_BODY_OBS)]
        bc = np.ones(b2.shape[:2]) if obs.body_2d_conf is None else obs.body_2d_conf
        bc = bc[:, list(_BODY_OBS)] if bc.shape[1] != b2.shape[1] else bc
        bw = bc * np.all(np.isfinite(b2), axis=-1) * valid[:, None]
    else:
        b2, bw = np.zeros((T, len(BODY_LANDMARKS), 2)), np.zeros((T, len(BODY_LANDMARKS)))
    if obs.hand_2d is not None:
        h2 = obs.hand_2d
        hc = np.ones(h2.shape[:3]) if obs.hand_2d_conf is None else obs.hand_2d_conf
        hw = hc * np.all(np.isfinite(h2), axis=-1) * valid[:, None, None]
    else:
        h2, hw = np.zeros((T, 2, 21, 2)), np.zeros((T, 2, 21))
    if obs.hand_local_3d is not None:
        local_np = obs.hand_local_3d
        lc = np.ones((T, 2)) if obs.hand_local_conf is None else obs.hand_local_conf
        finite = np.all(np.isfinite(local_np), axis=(2, 3))
        lw = lc * finite * valid[:, None]
        local = normalise_local(t(_finite_or_zero(local_np)))
        local = torch.where(t(finite)[..., None, None] > 0, local, 0.0)
    else:
        local, lw = torch.zeros(T, 2, 21, 3, dtype=dtype), np.zeros((T, 2))
    # One confidence per hand and frame for the repairer: the tracker's best evidence.
    hand_conf = np.maximum(hw.mean(axis=-1), lw)
    body_3d, body_3d_w = _body_3d_evidence(obs)
    return Evidence(
        K=t(obs.intrinsics),
        body_2d=t(_finite_or_zero(b2)),
        body_w=t(bw),
        hand_2d=t(_finite_or_zero(h2)),
        hand_w=t(hw),
        local=local,
        local_w=t(lw),
        hand_conf=np.clip(hand_conf, 0.0, 1.0),
        body_3d=body_3d,
        body_3d_w=body_3d_w,
    )


def _body_3d_evidence(obs: Observations) -> tuple[np.ndarray, np.ndarray]:
    """(T, 6, 3) the frame-wise 3D body's shoulders, elbows and wrists minus its neck [m],
    and (T, 6) their weights: ``init_body_3d_conf`` (1 where the observer gives none) of
    the point and of the neck, zero where either is not finite or the frame is invalid."""
    T, rows = obs.frames, list(_BODY_OBS)
    if obs.init_body_3d is None:
        return np.zeros((T, len(ARM_ROWS), 3)), np.zeros((T, len(ARM_ROWS)))
    points = np.asarray(obs.init_body_3d, dtype=np.float64)[:, rows]  # (T, 7, 3)
    conf = (
        np.ones((T, len(rows)))
        if obs.init_body_3d_conf is None
        else np.asarray(obs.init_body_3d_conf, dtype=np.float64)[:, rows]
    )
    w = conf * np.all(np.isfinite(points), axis=-1) * obs.valid[:, None]
    rel = points[:, 1:] - points[:, :1]
    weight = w[:, 1:] * w[:, :1]
    return _finite_or_zero(rel) * (weight > 0)[..., None], weight


def body_3d_term(
    body: np.ndarray, ev: Evidence, weight: float, sigma_m: float, robust: str
) -> tuple[float, np.ndarray]:
    """λ_3D^b Σ c ρ(|(J_j − J_neck) − (X_j − X_neck)|² / σ²) over the arm landmarks and
    frames, and its gradient with respect to the model's body landmarks ``body``
    (T, 7, 3) [m] (camera-translation free: the camera increments cancel in the
    differences). The frame-wise 3D body is the only evidence of the arms' depth that
    2D keypoints do not give (the paper's eq. 4 has no such term; ``weights.body_3d=0``
    switches it off)."""
    grad = np.zeros(body.shape, dtype=np.float64)
    if weight <= 0 or not np.any(ev.body_3d_w > 0):
        return 0.0, grad
    r = (body[:, 1:] - body[:, :1]) - ev.body_3d  # (T, 6, 3)
    s = np.sum(r * r, axis=-1) / sigma_m**2
    rho, drho = rho_array(s, ROBUST_CODES[robust])
    value = weight * float(np.sum(ev.body_3d_w * rho))
    g = (weight * ev.body_3d_w * drho * 2.0 / sigma_m**2)[..., None] * r
    grad[:, 1:] = g
    grad[:, 0] = -g.sum(axis=1)
    return value, grad


def observed_sides(ev: Evidence) -> np.ndarray:
    """(2,) whether any frame has evidence of each side's arm or hand: body 2D or 3D of
    its shoulder, elbow or wrist, or its hand tracked."""
    body_w = np.asarray(ev.body_w)  # (T, 7): neck, L/R shoulder, L/R elbow, L/R wrist
    hand = np.asarray(ev.hand_w).max(axis=(0, 2), initial=0.0) + np.asarray(ev.local_w).max(
        axis=0, initial=0.0
    )
    return np.array(
        [
            body_w[:, [1 + s, 3 + s, 5 + s]].max(initial=0.0) > 0
            or ev.body_3d_w[:, [s, 2 + s, 4 + s]].max(initial=0.0) > 0
            or hand[s] > 0
            for s in range(2)
        ]
    )


def evidence_conf(obs: Observations) -> np.ndarray:
    """(T, 2) per-frame hand confidence: the tracker's mean 2D confidence or its local-3D
    confidence, whichever is higher (0 where the hand was not seen)."""
    return evidence(obs, torch.float64).hand_conf
