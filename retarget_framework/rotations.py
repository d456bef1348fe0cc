"""Rotation-matrix helpers on numpy: projection onto SO(3), temporal smoothing, averaging.

Shared by the reconstruction (the torso root is smoothed in time), the target extractors
(the person's torso frame, the palm calibration of eq. 11) and the metrics, so each of
these is defined once.
"""

from __future__ import annotations

import numpy as np

from retarget_framework.temporal import gaussian_smooth_valid
from retarget_framework.types import FloatArray

MEDIAN_ITERATIONS = 50  # Weiszfeld steps of rotation_median (converges in < 10 here)
MEDIAN_TOLERANCE_RAD = 1e-10  # stop when an update turns the estimate by less than this
MEDIAN_MIN_DISTANCE_RAD = 1e-9  # a sample this close to the estimate gets a capped weight


def nearest_rotation(M: FloatArray) -> FloatArray:
    """(..., 3, 3) the rotation nearest each matrix (Frobenius), by SVD with det = +1."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=np.float64))
    fix = np.ones((*U.shape[:-1],))
    fix[..., 2] = np.sign(np.linalg.det(U @ Vt))
    return (U * fix[..., None, :]) @ Vt


def smooth_rotations(
    R: FloatArray, sigma_frames: float, ok: np.ndarray | None = None
) -> FloatArray:
    """(T, 3, 3) rotations smoothed along time by a Gaussian of ``sigma_frames``.

    Rotations are averaged in the embedding (a weighted mean of the matrices, normalised
    convolution so frames where ``ok`` is false or R is not finite get no weight) and
    projected back onto SO(3): for the few-degree spread within a kernel this is the
    chordal mean. Frames that are not ``ok`` are returned as they are. Fewer than three
    usable frames, or ``sigma_frames <= 0``, return the input unchanged.
    """
    R = np.asarray(R, dtype=np.float64)
    good = np.all(np.isfinite(R), axis=(1, 2))
    if ok is not None:
        good &= np.asarray(ok, dtype=bool)
    if sigma_frames <= 0 or good.sum() < 3:
        return R.copy()
    mean = gaussian_smooth_valid(R, sigma_frames, good)
    projected = nearest_rotation(np.where(good[:, None, None], mean, np.eye(3)))
    return np.where(good[:, None, None], projected, R)


def _exp(w: FloatArray) -> FloatArray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(w).as_matrix()


def _log(R: FloatArray) -> FloatArray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_rotvec()


def rotation_median(R: FloatArray, weights: FloatArray | None = None) -> FloatArray:
    """(3, 3) geodesic L1 median of (N, 3, 3) rotations (weighted Weiszfeld on SO(3)).

    The rotation minimising sum_i w_i · angle(R_i, M): unlike the mean it is not pulled
    by a minority of outlying samples (a hand seen in a few wrongly oriented frames), so
    a calibration built from several frames survives a bad one. Starts at the chordal
    mean; each step moves along the weighted mean of the unit tangent directions
    (Hartley, Aftab & Trumpf, "L1 rotation averaging using the Weiszfeld algorithm",
    CVPR 2011).
    """
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    n = R.shape[0]
    if n == 0:
        raise ValueError("rotation_median needs at least one rotation")
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64).reshape(n)
    if not np.all(np.isfinite(w)) or w.min() < 0 or w.sum() <= 0:
        raise ValueError("rotation_median weights must be finite, >= 0 and not all zero")
    M = nearest_rotation(np.einsum("n,nij->ij", w, R))
    for _ in range(MEDIAN_ITERATIONS):
        tangents = _log(np.einsum("ji,njk->nik", M, R))  # (N, 3) R_i in M's tangent space
        dist = np.linalg.norm(tangents, axis=1)
        inv = w / np.maximum(dist, MEDIAN_MIN_DISTANCE_RAD)
        step = (inv[:, None] * tangents).sum(axis=0) / inv.sum()
        M = M @ _exp(step)
        if np.linalg.norm(step) < MEDIAN_TOLERANCE_RAD:
            break
    return M


def bridge_rotation_gaps(
    R: FloatArray, seen: np.ndarray, max_gap_frames: int
) -> tuple[FloatArray, np.ndarray]:
    """Rotations (T, 3, 3) with each unseen gap of at most ``max_gap_frames`` frames that
    has a seen frame on both sides filled by the geodesic interpolation (slerp) between
    those two frames, and the (T,) mask of frames seen or so filled.

    A detector that loses a hand for a frame or two leaves that frame's rotation to
    whatever filled it (a held or drifting estimate); bridged, the rotation moves on the
    shortest path between its observed neighbours. Leading and trailing gaps, and longer
    ones, are left as they are (unfilled in the mask).
    """
    R = np.asarray(R, dtype=np.float64).copy()
    seen = np.asarray(seen, dtype=bool)
    filled = seen.copy()
    T = seen.shape[0]
    t = 0
    while t < T:
        if seen[t]:
            t += 1
            continue
        end = t
        while end < T and not seen[end]:
            end += 1
        if t > 0 and end < T and end - t <= max_gap_frames:
            a, b = t - 1, end
            relative = _log(R[a].T @ R[b])  # (3,) [rad]
            w = (np.arange(t, end) - a) / (b - a)  # (gap,)
            R[t:end] = R[a] @ _exp(w[:, None] * relative)
            filled[t:end] = True
        t = end
    return R, filled
