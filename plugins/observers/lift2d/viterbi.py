"""Choosing each segment's candidate over time: the best state sequence of a batch of
binary-choice chains, a prior cost per state plus the squared jump of the points between
consecutive frames (a Viterbi pass)."""

from __future__ import annotations

import numpy as np

from retarget_framework.types import FloatArray

__all__ = ["path_cost", "viterbi"]

VITERBI_CHUNK = 256  # frames whose transition costs are formed at once (bounds memory)


def viterbi(cost: FloatArray, points: FloatArray, sigma: float) -> np.ndarray:
    """Best state per frame of a batch of binary-choice chains over time.

    Args:
        cost: (B, T, S) prior cost of each state (NaN or inf are not allowed: use a
            large finite cost for an implausible state).
        points: (B, T, S, P, 3) the points each state places [m]; a point NaN in either
            of two consecutive frames adds no transition cost.
        sigma: the displacement between consecutive frames that costs one unit [m].

    Returns:
        (B, T) state indices minimising ``Σ_t cost + Σ_t |Δ points|² / sigma²``; ties go
        to the lower state index.
    """
    B, T, S = cost.shape
    if T == 0:
        return np.zeros((B, 0), dtype=np.int64)
    acc = cost[:, 0].copy()
    back = np.zeros((B, T, S), dtype=np.int64)
    for start in range(1, T, VITERBI_CHUNK):
        stop = min(start + VITERBI_CHUNK, T)
        jumps = _jumps(points[:, start - 1 : stop], sigma)  # (B, stop - start, S_prev, S)
        for i, t in enumerate(range(start, stop)):
            total = acc[:, :, None] + jumps[:, i]
            back[:, t] = np.argmin(total, axis=1)
            acc = np.min(total, axis=1) + cost[:, t]
    path = np.zeros((B, T), dtype=np.int64)
    path[:, -1] = np.argmin(acc, axis=1)
    rows = np.arange(B)
    for t in range(T - 1, 0, -1):
        path[:, t - 1] = back[rows, t, path[:, t]]
    return path


def _jumps(points: FloatArray, sigma: float) -> FloatArray:
    """(B, n − 1, S, S) squared displacements / sigma² between consecutive frames of
    (B, n, S, P, 3) points, previous state first; NaN points add nothing."""
    step = points[:, 1:, None, :] - points[:, :-1, :, None]  # (B, n-1, S_prev, S, P, 3)
    return np.sum(np.where(np.isfinite(step), step, 0.0) ** 2, axis=(-1, -2)) / sigma**2


def path_cost(cost: FloatArray, points: FloatArray, sigma: float, path: np.ndarray) -> FloatArray:
    """(B,) the objective :func:`viterbi` minimises, of the state sequences ``path`` (B, T)."""
    B, T, _ = cost.shape
    rows = np.arange(B)[:, None]
    total = np.take_along_axis(cost, path[..., None], axis=2)[..., 0].sum(axis=1)
    if T > 1:
        chosen = points[rows, np.arange(T)[None], path]  # (B, T, P, 3)
        step = np.diff(chosen, axis=1)
        total = (
            total + np.sum(np.where(np.isfinite(step), step, 0.0) ** 2, axis=(1, 2, 3)) / sigma**2
        )
    return total
