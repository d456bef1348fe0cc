"""Segment lengths: one frame's uncertainty about the sequence's length, and bone-length
consistency (a segment is at least as long as its projection in every frame)."""

from __future__ import annotations

import numpy as np

from retarget_framework.types import BoolArray, FloatArray

__all__ = ["LENGTH_MAX_RATIO", "LENGTH_SIGMA", "consistent_length", "projected_length"]

# Per-frame uncertainty of a segment's length: where a keypoint sits on the joint varies
# by a few % of the segment; keypoint noise adds :data:`.body.KEYPOINT_SIGMA_PX`.
LENGTH_SIGMA = 0.025  # one frame's bone length about the sequence's (keypoint placement)
LENGTH_QUANTILE = 0.9  # of a segment's projected lengths, for bone-length consistency
LENGTH_MAX_RATIO = 1.25  # a segment is at most this many times its prior length


def projected_length(parent: FloatArray, child_ray: FloatArray, ok: BoolArray) -> float:
    """Bone-length consistency: a segment is at least as long as the distance from its
    parent to its child's ray in every frame; the 90th percentile of those distances over
    the frames (robust to a few wrong keypoints) is its length's lower bound [m], NaN
    without any frame.

    ``parent`` (..., 3) and ``child_ray`` (..., 3) with ``ok`` (...) over frames and sides;
    a trailing candidate axis (``parent`` (..., C, 3), ``ok`` (...)) takes the smallest
    distance over the candidates (when the parent is one of them).
    """
    if not ok.any():
        return float("nan")
    p, d = parent[ok], child_ray[ok]
    lam = np.sum(p * d, axis=-1) / np.sum(d * d, axis=-1)
    shortest = np.linalg.norm(lam[..., None] * d - p, axis=-1)
    if shortest.ndim > 1:
        shortest = shortest.min(axis=-1)
    return float(np.quantile(shortest, LENGTH_QUANTILE))


def consistent_length(prior: float, projected: float) -> float:
    """The prior length, or the projected lower bound where longer (capped)."""
    if not np.isfinite(projected):
        return prior
    return float(np.clip(projected, prior, LENGTH_MAX_RATIO * prior))
