"""The lift's geometry: viewing rays, the two points of a ray at a segment's length from
its placed parent, and each branch's most probable child under an uncertain length and a
pose prior; with the cost shape the priors share."""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from retarget_framework.geometry import unit
from retarget_framework.types import BoolArray, FloatArray

__all__ = [
    "EPS",
    "FLEXION_SIGMA_RAD",
    "MIN_KEYPOINT_CONF",
    "back_project",
    "direction",
    "hinge",
    "ray_sphere",
    "rays",
    "segment_candidates",
]

MIN_KEYPOINT_CONF = 0.2  # keypoints less confident than this are not lifted
SEGMENT_GRID = 49  # depth candidates per branch of a segment (step 2.5 % of its length)
SEGMENT_REACH = 1.2  # ...out to this many segment lengths from the ray's nearest point
FLEXION_SIGMA_RAD = 0.15  # beyond a joint range, this much costs one unit
EPS = 1e-12
# Directions in the lift are NaN where undefined (a zero or non-finite vector).
direction = functools.partial(unit, min_norm=EPS, undefined=np.nan)


def rays(pixels: FloatArray, K: FloatArray) -> FloatArray:
    """(..., 3) viewing rays with unit depth (z = 1) of (..., 2) pixels, camera axes."""
    pixels = np.asarray(pixels, dtype=np.float64)
    xy = (pixels - K[:2, 2]) / np.diag(K)[:2]
    return np.concatenate([xy, np.ones((*pixels.shape[:-1], 1))], axis=-1)


def back_project(pixels: FloatArray, depth_m: FloatArray, K: FloatArray) -> FloatArray:
    """(..., 3) camera points [m] at depth ``depth_m`` (...) on the rays of (..., 2) pixels."""
    return rays(pixels, K) * np.asarray(depth_m, dtype=np.float64)[..., None]


def ray_sphere(
    parent: FloatArray, ray: FloatArray, length: FloatArray
) -> tuple[FloatArray, BoolArray]:
    """The points on ``ray`` (..., 3) at ``length`` (...) [m] from ``parent`` (..., 3).

    Returns the roots (..., 2, 3), nearer to the camera first, and (...) ``touching``:
    the ray passes farther than ``length`` from the parent (the projection is longer than
    the segment), and both roots are the ray's point nearest the parent (the segment lies
    in the plane through the parent perpendicular to the ray).
    """
    dd = np.sum(ray * ray, axis=-1)
    dp = np.sum(ray * parent, axis=-1)
    pp = np.sum(parent * parent, axis=-1)
    disc = dp**2 - dd * (pp - np.asarray(length) ** 2)
    touching = ~(disc > 0)
    root = np.sqrt(np.where(touching, 0.0, disc))
    lam = (dp[..., None] + np.stack([-root, root], axis=-1)) / dd[..., None]  # (..., 2)
    return lam[..., None] * ray[..., None, :], touching


def segment_candidates(
    parent: FloatArray,
    ray: FloatArray,
    length: float | FloatArray,
    sigma_length: float | FloatArray,
    prior: Callable[[FloatArray], FloatArray],
) -> tuple[FloatArray, FloatArray]:
    """The most probable child point on each side of the parent's depth, under an
    uncertain segment length and a pose prior.

    The child lies on ``ray`` (..., 3); ``parent`` (..., 3) [m] is placed. Along the ray,
    measured from the point nearest the parent, a child at signed distance ``s`` makes a
    segment of length ``sqrt(h² + s²)`` (``h`` the parent's distance to the ray): its cost
    is ``((sqrt(h² + s²) − length) / sigma_length)² + prior(child)``. Each branch
    (``s ≤ 0``, nearer the camera; ``s ≥ 0``, farther) keeps its minimum over a grid of
    :data:`SEGMENT_GRID` points out to ``SEGMENT_REACH · length``, refined by a parabola.
    With an exact length and a flat prior this is :func:`ray_sphere`; where the length
    cannot tell (the segment nearly perpendicular to its ray, so that a small length
    error is a large out-of-plane angle), the prior decides instead of the noise.

    Args:
        parent: (..., 3) [m].
        ray: (..., 3) the child's viewing ray (any length).
        length: (...) the segment's expected length [m].
        sigma_length: (...) its uncertainty [m] (proportions and keypoint noise).
        prior: maps children (..., G, 3) [m] to their prior cost (..., G).

    Returns:
        children (..., 2, 3) [m], nearer branch first, and their costs (..., 2).
    """
    batch = np.broadcast_shapes(parent.shape[:-1], ray.shape[:-1])
    parent = np.broadcast_to(parent, (*batch, 3))
    length = np.broadcast_to(np.asarray(length, dtype=np.float64), batch)
    sigma_length = np.broadcast_to(np.asarray(sigma_length, dtype=np.float64), batch)
    u = direction(np.broadcast_to(ray, (*batch, 3)))
    closest = np.sum(parent * u, axis=-1, keepdims=True) * u  # (..., 3)
    h2 = np.sum((closest - parent) ** 2, axis=-1)
    grid = np.linspace(0.0, SEGMENT_REACH, SEGMENT_GRID)  # in units of the length
    children = np.empty((*batch, 2, 3))
    costs = np.empty((*batch, 2))
    for branch, sign in enumerate((-1.0, 1.0)):
        s = sign * grid * length[..., None]  # (..., G) [m]
        pts = closest[..., None, :] + s[..., None] * u[..., None, :]
        seg = np.sqrt(h2[..., None] + s**2)
        c = ((seg - length[..., None]) / sigma_length[..., None]) ** 2 + prior(pts)
        c = np.where(np.isfinite(c), c, np.inf)
        i = np.argmin(c, axis=-1)
        # Parabolic refinement through the best grid point and its neighbours.
        j = np.clip(i, 1, SEGMENT_GRID - 2)
        c0, c1, c2 = (
            np.take_along_axis(c, (j + k)[..., None], axis=-1)[..., 0] for k in (-1, 0, 1)
        )
        with np.errstate(invalid="ignore", divide="ignore"):
            denom = c0 - 2.0 * c1 + c2
            shift = np.where(denom > 0, 0.5 * (c0 - c2) / denom, 0.0)
        shift = np.where(np.isfinite(shift) & (i == j), np.clip(shift, -1.0, 1.0), 0.0)
        step = grid[1] * length * sign
        best = np.take_along_axis(s, i[..., None], axis=-1)[..., 0] + shift * step
        best = sign * np.maximum(sign * best, 0.0)
        children[..., branch, :] = closest + best[..., None] * u
        costs[..., branch] = np.take_along_axis(c, i[..., None], axis=-1)[..., 0]
    return children, costs


def hinge(x: FloatArray) -> FloatArray:
    return np.maximum(x, 0.0) ** 2
