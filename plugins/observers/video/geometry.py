"""Camera geometry of MediaPipe's landmarks, shared by the video and pose-file observers:
default intrinsics, metric landmarks placed in the camera by their reprojection, a hand
aligned to its image, and hand detections assigned to the person's wrists."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from retarget_framework.geometry import project
from retarget_framework.types import HAND_MCP, HAND_WRIST, BoolArray, FloatArray, IntArray

__all__ = [
    "HAND_GATE_FOREARMS",
    "MIN_GATE_PX",
    "MIN_PLACE_VISIBILITY",
    "assign_hands",
    "default_intrinsics",
    "palm_size",
    "place_in_camera",
    "similarity_align",
]

MIN_PLACE_VISIBILITY = 0.5  # pose landmarks below this visibility do not steer the placement
# A detected hand belongs to a wrist within this many forearm lengths (image space).
HAND_GATE_FOREARMS = 1.0
MIN_GATE_PX = 8.0
MIN_DEPTH_M = 0.1  # a placed body closer than this to the camera is not trusted [m]
PLACE_GN_ITERATIONS = 5  # Gauss-Newton steps after the linear solve (converges in ~3)
MIN_PLACE_POINTS = 3  # 3 unknowns need at least 2 points; 3 make the fit over-determined


def default_intrinsics(width: int, height: int, focal_px: float | None = None) -> FloatArray:
    """(3, 3) pinhole matrix [px], principal point at the image centre.

    Without a focal length the diagonal ``sqrt(W² + H²)`` is used — SAM 3D Body's default
    when its FOV estimator is off (formats.md §2), so sources of one video agree; it is a
    ~53° diagonal field of view, typical of webcams and phone main cameras.
    """
    f = float(np.hypot(width, height)) if focal_px is None else float(focal_px)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def place_in_camera(
    local_m: FloatArray, pixels: FloatArray, weight: FloatArray, K: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Translate each frame's metric landmarks so that they reproject onto the keypoints.

    Solves ``min_t Σ_i w_i ‖π(X_i + t) − u_i‖²`` per frame: a linear solve of the
    cross-multiplied projection equations (exact for noise-free data), then Gauss-Newton on
    the true reprojection error. The landmarks' orientation is kept: MediaPipe's world
    landmarks are already expressed in camera-aligned axes.

    Args:
        local_m: (T, P, 3) landmarks [m] in camera axes, any origin (MediaPipe: hip centre).
        pixels: (T, P, 2) their 2D keypoints [px].
        weight: (T, P) confidences; points with weight 0 (or non-finite data) are ignored.
        K: (3, 3) intrinsics [px].

    Returns:
        (T, 3) translations [m] (NaN where a frame has fewer than :data:`MIN_PLACE_POINTS`
        usable points or the solution lies behind the camera) and (T,) RMS reprojection
        error [px] of the weighted points.
    """
    T = local_m.shape[0]
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    ok = np.isfinite(local_m).all(-1) & np.isfinite(pixels).all(-1) & (weight > 0)
    w = np.where(ok, weight, 0.0)
    X = np.where(ok[..., None], local_m, 0.0)
    u = np.where(ok[..., None], pixels, 0.0)
    du, dv = u[..., 0] - cx, u[..., 1] - cy
    # Rows a·t = b of f(X+tx) − du(Z+tz) = 0 and f(Y+ty) − dv(Z+tz) = 0.
    zeros = np.zeros_like(du)
    A = np.stack(
        [
            np.stack([np.full_like(du, fx), zeros, -du], -1),
            np.stack([zeros, np.full_like(dv, fy), -dv], -1),
        ],
        axis=2,
    ).reshape(T, -1, 3)
    b = np.stack([du * X[..., 2] - fx * X[..., 0], dv * X[..., 2] - fy * X[..., 1]], -1).reshape(
        T, -1
    )
    ww = np.repeat(w, 2, axis=1)
    enough = ok.sum(1) >= MIN_PLACE_POINTS
    t = np.full((T, 3), np.nan)
    if not enough.any():
        return t, np.full(T, np.nan)
    At = A[enough] * ww[enough, :, None]
    normal = np.einsum("tni,tnj->tij", At, A[enough])
    rhs = np.einsum("tni,tn->ti", At, b[enough])
    sol = _solve_frames(normal + 1e-9 * np.eye(3), rhs)
    Xe, ue, we = X[enough], u[enough], w[enough]
    for _ in range(PLACE_GN_ITERATIONS):
        P = Xe + sol[:, None, :]
        Z = np.maximum(P[..., 2], MIN_DEPTH_M)
        r = np.stack([fx * P[..., 0] / Z + cx, fy * P[..., 1] / Z + cy], -1) - ue
        J = np.zeros((*Z.shape, 2, 3))
        J[..., 0, 0] = fx / Z
        J[..., 0, 2] = -fx * P[..., 0] / Z**2
        J[..., 1, 1] = fy / Z
        J[..., 1, 2] = -fy * P[..., 1] / Z**2
        Jw = J * we[..., None, None]
        H = np.einsum("tpki,tpkj->tij", Jw, J)
        g = np.einsum("tpki,tpk->ti", Jw, r)
        sol = sol - _solve_frames(H + 1e-9 * np.eye(3), g)
    P = Xe + sol[:, None, :]
    in_front = (P[..., 2] > MIN_DEPTH_M) | (we == 0)
    good = in_front.all(1)
    r = project(P, K) - ue  # NaN at a point behind the camera, which only a weight-0 point
    # of a good frame can be: it adds nothing to the error
    sq = np.where(we > 0, we * (r**2).sum(-1), 0.0)
    rms = np.sqrt(sq.sum(1) / np.maximum(we.sum(1), 1e-12))
    t_enough = np.where(good[:, None], sol, np.nan)
    t[enough] = t_enough
    err = np.full(T, np.nan)
    err[enough] = np.where(good, rms, np.nan)
    return t, err


def _solve_frames(A: FloatArray, b: FloatArray) -> FloatArray:
    """``A[t] x[t] = b[t]`` for (T, 3, 3) and (T, 3); NaN for a frame whose system is
    singular or not finite (degenerate points, overflowing weights) instead of failing
    every frame of the batch."""
    try:
        return np.asarray(np.linalg.solve(A, b[..., None])[..., 0], dtype=np.float64)
    except np.linalg.LinAlgError:
        out = np.full(b.shape, np.nan)
        for t in range(A.shape[0]):
            try:
                out[t] = np.linalg.solve(A[t], b[t])
            except np.linalg.LinAlgError:
                continue
        return out


def similarity_align(source: FloatArray, target: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Rotation R (det +1) and scale s of ``target ≈ s R source + c`` (Umeyama), per frame.

    Args:
        source: (N, P, 3) points (e.g. a hand's metric landmarks [m]).
        target: (N, P, 3) the same points in another frame (e.g. pixels with relative
            depth on the x scale [px]).

    Returns:
        (N, 3, 3) rotations and (N,) scales (target units per source unit).
    """
    a = source - source.mean(axis=1, keepdims=True)
    b = target - target.mean(axis=1, keepdims=True)
    cov = np.einsum("npi,npj->nij", b, a)
    U, S, Vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.zeros_like(cov)
    D[:, 0, 0] = 1.0
    D[:, 1, 1] = 1.0
    D[:, 2, 2] = d
    R = U @ D @ Vt
    var = (a**2).sum(axis=(1, 2))
    s = (S[:, 0] + S[:, 1] + d * S[:, 2]) / np.maximum(var, 1e-18)
    return R, s


def palm_size(hand: FloatArray) -> FloatArray:
    """(...,) mean wrist-to-MCP distance of (..., 21, D) hand landmarks (the paper's s)."""
    local = hand[..., list(HAND_MCP), :] - hand[..., HAND_WRIST : HAND_WRIST + 1, :]
    return np.linalg.norm(local, axis=-1).mean(axis=-1)


def assign_hands(
    det_wrist_px: FloatArray,
    det_present: BoolArray,
    det_label_side: IntArray,
    body_wrist_px: FloatArray,
    body_present: BoolArray,
    gate_px: FloatArray,
) -> IntArray:
    """The person's side (0 left, 1 right, -1 dropped) of every detected hand.

    With a body in the frame, detections are matched to the body's left/right wrists by
    minimum total pixel distance (Hungarian; with ≤ 2 hands, the better of the two
    pairings); a detection farther than ``gate_px`` from its wrist belongs to nobody (a
    false detection or another person's hand) and is dropped. Without a body, the
    tracker's label decides (``det_label_side``, already converted to the person's side);
    of two detections claiming one side, the one nearest that side's last assigned hand
    continues it (a hand does not jump across the image between frames, and MediaPipe's
    most confident detection can be a false, tiny "hand" at the image's edge while the
    real one is the second: ``benchmarks/video.py`` counts such frames on
    ``hand_open_close.mp4``), the first (MediaPipe's most confident) while the side has
    none yet; the other is dropped.

    Args:
        det_wrist_px: (T, D, 2) wrist pixel of each detection slot.
        det_present: (T, D) slot holds a detection.
        det_label_side: (T, D) the side the tracker's label implies (0/1).
        body_wrist_px: (T, 2, 2) the body model's left/right wrist pixels.
        body_present: (T,) the frame has a trusted body.
        gate_px: (T,) largest accepted detection-to-wrist distance [px].

    Returns:
        (T, D) sides.
    """
    T, D = det_present.shape
    side = np.full((T, D), -1, dtype=np.int64)
    last = np.full((2, 2), np.nan)  # each side's last assigned wrist [px]
    for t in range(T):
        # A detection without a finite wrist cannot be placed (a damaged cache entry).
        dets = np.flatnonzero(det_present[t] & np.isfinite(det_wrist_px[t]).all(axis=-1))
        if dets.size == 0:
            continue
        if body_present[t] and np.isfinite(body_wrist_px[t]).all():
            cost = np.linalg.norm(
                det_wrist_px[t, dets, None, :] - body_wrist_px[t, None, :, :], axis=-1
            )
            rows, cols = linear_sum_assignment(cost)
            for r, c in zip(rows, cols, strict=True):
                if cost[r, c] <= gate_px[t]:
                    side[t, dets[r]] = c
        else:
            for s in (0, 1):
                claim = dets[det_label_side[t, dets] == s]
                if claim.size == 0:
                    continue
                pick = claim[0]
                if claim.size > 1 and np.isfinite(last[s]).all():
                    pick = claim[
                        np.argmin(np.linalg.norm(det_wrist_px[t, claim] - last[s], axis=-1))
                    ]
                side[t, pick] = s
        for d in np.flatnonzero(side[t] >= 0):
            last[side[t, d]] = det_wrist_px[t, d]
    return side
