"""Temporal helpers shared by reconstructors, repairers and metrics (vectorised over frames)."""

from __future__ import annotations

import numpy as np

from retarget_framework.geometry import unit
from retarget_framework.types import HAND_MCP, HAND_WRIST, BoolArray, FloatArray, HumanMotion

ROUNDTRIP_JUMP = 0.35  # a hand frame this far (palm-scale units) from both neighbours...
ROUNDTRIP_AGREE = 0.5  # ...while the neighbours are within this fraction of the jump


def bridge_gaps(values: FloatArray) -> tuple[FloatArray, list[tuple[int, int]] | None]:
    """Linearly interpolate rows (T, D) holding NaN between finite rows; hold at the ends.

    Returns the filled array and the bridged frame spans (inclusive), or ``None`` spans
    (and the input unchanged) when no row is finite.
    """
    values = np.asarray(values, dtype=np.float64)
    T = values.shape[0]
    good = np.all(np.isfinite(values.reshape(T, -1)), axis=1)
    if not good.any():
        return values, None
    if good.all():
        return values, []
    t = np.arange(T)
    flat = values.reshape(T, -1)
    filled = np.empty_like(flat)
    for d in range(flat.shape[1]):
        filled[:, d] = np.interp(t, t[good], flat[good, d])
    spans = []
    bad = ~good
    edges = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(np.int8), [0]])))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        spans.append((int(start), int(stop - 1)))
    return filled.reshape(values.shape), spans


def canonical_hands(elbow: FloatArray, wrist: FloatArray, side: int) -> FloatArray:
    """A neutral flat hand (T, 21, 3) continuing the forearm, for hands never observed."""
    x = unit(wrist - elbow)
    ref = np.broadcast_to(np.array([0.0, 0.0, -1.0]), x.shape)
    y = unit(np.cross(x, ref) * (1.0 if side == 0 else -1.0))
    # Fingers in the hand frame (x along the hand, y across it) [m].
    rows = np.array([0.0, 0.04, 0.06, 0.08, 0.10])
    local = [np.zeros(2)]
    for finger, lateral in enumerate((-0.035, -0.02, 0.0, 0.02, 0.035)):
        base = 0.03 if finger == 0 else 0.09
        for k in range(4):
            local.append(np.array([base + rows[k + 1] * 0.5, lateral]))
    pts = np.array(local)  # (21, 2)
    return wrist[:, None, :] + pts[None, :, :1] * x[:, None, :] + pts[None, :, 1:] * y[:, None, :]


def normalised_local_hands(hands: FloatArray) -> FloatArray:
    """Wrist-centred landmarks divided by palm scale s = mean |MCP - wrist| (eq. 3)."""
    local = hands - hands[..., HAND_WRIST : HAND_WRIST + 1, :]
    scale = np.mean(np.linalg.norm(local[..., list(HAND_MCP), :], axis=-1), axis=-1)
    return local / np.maximum(scale, 1e-9)[..., None, None]


def roundtrip_outliers(motion: HumanMotion) -> BoolArray:
    """(T, H) frames far from both neighbours while the neighbours agree (section IV-A).

    Distances are mean landmark displacements of the palm-normalised local hand.
    """
    local = normalised_local_hands(motion.hands)  # (T, H, 21, 3)
    out = np.zeros(motion.hand_valid.shape, dtype=bool)
    if motion.frames < 3:
        return out
    prev_d = np.linalg.norm(local[1:-1] - local[:-2], axis=-1).mean(axis=-1)
    next_d = np.linalg.norm(local[1:-1] - local[2:], axis=-1).mean(axis=-1)
    span_d = np.linalg.norm(local[2:] - local[:-2], axis=-1).mean(axis=-1)
    jump = np.minimum(prev_d, next_d)
    out[1:-1] = (jump > ROUNDTRIP_JUMP) & (span_d < ROUNDTRIP_AGREE * jump)
    return out
