"""Temporal windows: the overlapping spans a long sequence is solved in, the weights that
blend them at the seams, and each window's slice of the evidence."""

from __future__ import annotations

import numpy as np
import torch

from retarget_plugins.reconstruction.unified.evidence import Evidence

MIN_WINDOW_FRAMES = 16  # shorter windows leave the temporal terms too little context


def mean_values(
    values: list[list[tuple[float, float]]], spans: list[tuple[int, int]]
) -> list[tuple[float, float]]:
    """Each stage's (start, end) objective averaged over windows, weighted by length."""
    if not values or not values[0]:
        return []
    n = np.array([b - a for a, b in spans], dtype=np.float64)
    v = np.array(values, dtype=np.float64)  # (windows, stages, 2)
    mean = np.tensordot(n / n.sum(), v, axes=1)
    return [(float(a), float(b)) for a, b in mean]


def windows(frames: int, size: int, overlap: int) -> list[tuple[int, int]]:
    """Spans ``[a, b)`` covering ``0..frames``: as few as keep each at most ``size`` frames
    with consecutive spans sharing at least ``overlap`` frames, all of one length and
    evenly spaced; a sequence of at most ``size`` frames is one span. The work is
    ``frames + (n − 1) · overlap``, linear in the length."""
    if frames <= size:
        return [(0, frames)]
    n = -(-(frames - overlap) // (size - overlap))  # ceil
    length = -(-(frames + (n - 1) * overlap) // n)
    starts = np.round(np.linspace(0, frames - length, n)).astype(int)
    return [(int(a), int(a) + length) for a in starts]


def blend_weights(spans: list[tuple[int, int]]) -> list[np.ndarray]:
    """Per-span (b − a,) weights summing to one on every frame: a linear ramp across each
    overlap (down in the earlier span, up in the later one), 1 elsewhere, so each span's
    edge frames, which see one side's temporal context only, count least."""
    raw = []
    for i, (a, b) in enumerate(spans):
        t = np.arange(a, b) + 0.5
        w = np.ones(b - a)
        if i > 0:
            w = np.minimum(w, (t - a) / (spans[i - 1][1] - a))
        if i + 1 < len(spans):
            w = np.minimum(w, (b - t) / (b - spans[i + 1][0]))
        raw.append(w)
    total = np.zeros(spans[-1][1])
    for (a, b), w in zip(spans, raw, strict=True):
        total[a:b] += w
    return [w / total[a:b] for (a, b), w in zip(spans, raw, strict=True)]


def blend(
    parts: list[torch.Tensor], spans: list[tuple[int, int]], weights: list[np.ndarray], T: int
) -> torch.Tensor:
    """(T, ...) weighted sum of per-span tensors (b − a, ...)."""
    out = torch.zeros((T, *parts[0].shape[1:]), dtype=parts[0].dtype)
    for part, (a, b), w in zip(parts, spans, weights, strict=True):
        shape = (-1,) + (1,) * (part.dim() - 1)
        out[a:b] += torch.as_tensor(w, dtype=part.dtype).reshape(shape) * part
    return out


def slice_evidence(ev: Evidence, a: int, b: int) -> Evidence:
    """Frames ``a:b`` of every per-frame field (the intrinsics are shared)."""
    return Evidence(
        K=ev.K,
        body_2d=ev.body_2d[a:b],
        body_w=ev.body_w[a:b],
        hand_2d=ev.hand_2d[a:b],
        hand_w=ev.hand_w[a:b],
        local=ev.local[a:b],
        local_w=ev.local_w[a:b],
        hand_conf=ev.hand_conf[a:b],
        body_3d=ev.body_3d[a:b],
        body_3d_w=ev.body_3d_w[a:b],
    )
