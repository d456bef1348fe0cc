"""Temporal helpers shared by reconstructors, repairers and metrics (vectorised over frames)."""

from __future__ import annotations

import numpy as np

from retarget_framework.geometry import unit
from retarget_framework.types import HAND_MCP, HAND_WRIST, BoolArray, FloatArray

# Round-trip detection (section IV-A). Distances are mean landmark displacements of the
# palm-normalised local hand (eq. 3), in palm scales (one palm scale ≈ 8 cm).
ROUNDTRIP_JUMP = 0.35  # a span this far from both neighbouring states...
ROUNDTRIP_AGREE = 0.5  # ...while the neighbours are within this fraction of that distance
# A step into the span and the step out of it that point the same way are a fast motion
# passing through, not a round trip: the two steps must be this opposed (cosine below).
ROUNDTRIP_REVERSAL_COS = -0.3
# Weak evidence makes a departure more suspect: below this hand confidence the jump
# threshold is scaled by LOW_CONFIDENCE_JUMP_FACTOR.
LOW_CONFIDENCE = 0.5
LOW_CONFIDENCE_JUMP_FACTOR = 0.6
# Longest transient departure [frames] the detector looks for: a one-frame tracker
# artifact that a temporally regularised reconstruction partly followed spreads to its
# two neighbours.
ROUNDTRIP_MAX_SPAN = 3
MIN_DEPTH_M = 0.05  # a hand with a landmark closer to the camera than this is invalid [m]


def frame_ranges(mask: np.ndarray) -> str:
    """``"3-5, 9"`` for a (T,) mask true on frames 3, 4, 5 and 9 (first..last, inclusive)."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return "none"
    breaks = np.flatnonzero(np.diff(idx) > 1)
    starts = np.concatenate([idx[:1], idx[breaks + 1]])
    stops = np.concatenate([idx[breaks], idx[-1:]])
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in zip(starts, stops, strict=True))


def gaussian_smooth_valid(values: FloatArray, sigma_frames: float, ok: np.ndarray) -> FloatArray:
    """(T, ...) values smoothed along time by a Gaussian of ``sigma_frames`` [frames],
    by normalised convolution: frames where ``ok`` (T,) is false get no weight instead of
    pulling their neighbours toward zero, and are returned as they are. ``mode="nearest"``
    at the ends (a held value, no reflection)."""
    from scipy.ndimage import gaussian_filter1d

    values = np.asarray(values, dtype=np.float64)
    T = values.shape[0]
    ok = np.asarray(ok, dtype=bool)
    flat = values.reshape(T, -1)
    w = gaussian_filter1d(ok.astype(np.float64), sigma_frames, mode="nearest")
    num = gaussian_filter1d(np.where(ok[:, None], flat, 0.0), sigma_frames, axis=0, mode="nearest")
    smooth = np.where(ok[:, None], num / np.maximum(w, 1e-12)[:, None], flat)
    return smooth.reshape(values.shape)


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


def hand_depth_valid(hands: FloatArray, min_depth_m: float = MIN_DEPTH_M) -> BoolArray:
    """(T, H) hands whose landmarks (T, H, 21, 3) are finite and in front of the camera."""
    finite = np.all(np.isfinite(hands), axis=(-1, -2))
    with np.errstate(invalid="ignore"):
        return finite & np.all(np.nan_to_num(hands[..., 2], nan=-1.0) > min_depth_m, axis=-1)


def roundtrip_outliers(
    hands: FloatArray,
    confidence: FloatArray | None = None,
    *,
    jump: float = ROUNDTRIP_JUMP,
    agree: float = ROUNDTRIP_AGREE,
    reversal_cos: float = ROUNDTRIP_REVERSAL_COS,
    low_confidence: float = LOW_CONFIDENCE,
    low_confidence_factor: float = LOW_CONFIDENCE_JUMP_FACTOR,
    max_span: int = ROUNDTRIP_MAX_SPAN,
    min_depth_m: float = MIN_DEPTH_M,
) -> BoolArray:
    """(T, H) transient hand departures: round trips of section IV-A.

    A span of 1..``max_span`` frames is an outlier when its anchors, the frames just
    before and after it, are depth-valid and not themselves outliers, and

    - every frame of the span is further than ``jump`` from both anchors (``jump`` ×
      ``low_confidence_factor`` for frames whose ``confidence`` is below
      ``low_confidence``: a weakly observed departure is more suspect),
    - the anchors agree: their distance is below ``agree`` × the smallest departure,
    - the motion reverses: the step into the span and the step out of it are opposed
      (cosine below ``reversal_cos``), unlike a fast motion passing through;

    and every frame whose hand is not depth-valid (non-finite, or a landmark nearer than
    ``min_depth_m``) is one: no real hand is there. Distances are mean
    landmark displacements of the palm-normalised local hand (eq. 3).

    Args:
        hands: (T, H, 21, 3) camera-frame hand landmarks [m].
        confidence: (T, H) hand evidence in [0, 1] (default: all 1).
    """
    hands = np.asarray(hands, dtype=np.float64)
    T, H = hands.shape[:2]
    depth_ok = hand_depth_valid(hands, min_depth_m)
    out = ~depth_ok
    if T < 3:
        return out
    conf = np.ones((T, H)) if confidence is None else np.asarray(confidence, dtype=np.float64)
    local = normalised_local_hands(np.where(depth_ok[..., None, None], hands, 0.0))
    flat = local.reshape(T, H, -1)
    thresholds = np.where(conf < low_confidence, jump * low_confidence_factor, jump)

    def dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.linalg.norm(a - b, axis=-1).mean(axis=-1)

    for span in range(1, max_span + 1):
        if span + 2 > T:
            break
        n = T - span - 1  # spans starting at frames 1 .. T - span - 1
        before = np.arange(n)  # anchor frame index before each span
        after = before + span + 1
        anchors_ok = depth_ok[before] & depth_ok[after] & ~out[before] & ~out[after]  # (n, H)
        far = np.ones((n, H), dtype=bool)
        smallest = np.full((n, H), np.inf)
        for k in range(1, span + 1):
            frame = before + k
            d_prev = dist(local[frame], local[before])
            d_next = dist(local[frame], local[after])
            d = np.minimum(d_prev, d_next)
            far &= (d > thresholds[frame]) & depth_ok[frame]
            smallest = np.minimum(smallest, np.where(depth_ok[frame], d, np.inf))
        agreeing = dist(local[before], local[after]) < agree * smallest
        step_in = flat[before + 1] - flat[before]
        step_out = flat[after] - flat[after - 1]
        norms = np.linalg.norm(step_in, axis=-1) * np.linalg.norm(step_out, axis=-1)
        cos = np.sum(step_in * step_out, axis=-1) / np.maximum(norms, 1e-12)
        found = anchors_ok & far & agreeing & (cos < reversal_cos)
        for k in range(1, span + 1):
            out[before + k] |= found
    return out
