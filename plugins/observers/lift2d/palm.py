"""The rigid palm of the rig's average hand posed on its six keypoints: the two
weak-perspective candidates of a near-planar shape, their Gauss-Newton refinement on the
perspective reprojection, and the palm's apparent size."""

from __future__ import annotations

import numpy as np

from retarget_framework.types import (
    HAND_INDEX,
    HAND_LITTLE,
    HAND_MIDDLE,
    HAND_RING,
    HAND_THUMB,
    HAND_WRIST,
    FloatArray,
)
from retarget_plugins.human.rig.shape import (
    THUMB1_FLEXION_DIRECTION,
    THUMB1_REST_DIRECTION,
    RigShape,
)
from retarget_plugins.observers.lift2d.geometry import EPS, direction

__all__ = ["PALM_POINTS", "HandModel", "apparent_scale", "palm_candidates", "refine_palm"]

PALM_GN_ITERATIONS = 12
LOG_SCALE_LIMIT = 3.0  # a palm's apparent size stays within e^±3 of the prior's
PALM_POINTS = (
    HAND_WRIST,
    HAND_THUMB[0],
    HAND_INDEX[0],
    HAND_MIDDLE[0],
    HAND_RING[0],
    HAND_LITTLE[0],
)


class HandModel:
    """The rig's average hand for one side: palm template and finger chains (canonical
    hand axes x distal, y radial, z palmar; the right hand mirrored in y)."""

    def __init__(self, shape: RigShape, side: int) -> None:
        mirror = np.array([1.0, -1.0 if side == 1 else 1.0, 1.0])
        self.palm = (
            np.concatenate([np.zeros((1, 3)), shape.thumb_cmc[side][None], shape.finger_mcp[side]])
            * mirror
        )  # (6, 3) in PALM_POINTS order
        self.phalanges = shape.finger_phalanges[side]  # (4, 3)
        self.thumb = shape.thumb_segments[side]  # (3,)
        self.thumb_rest = direction(THUMB1_REST_DIRECTION * mirror)
        self.thumb_flex = direction(THUMB1_FLEXION_DIRECTION * mirror)


def palm_candidates(offsets_m: FloatArray, template: FloatArray) -> FloatArray:
    """(N, 2, 3, 3) the two weak-perspective rotations of a near-planar template (6, 3)
    whose image offsets from the wrist, at the wrist's depth, are ``offsets_m`` (N, 6, 2)
    [m] (the tilt ambiguity of a plane seen in weak perspective)."""
    centred = template - template.mean(axis=0)
    _, _, Vt = np.linalg.svd(centred)
    E = np.stack([Vt[0], Vt[1], np.cross(Vt[0], Vt[1])], axis=-1)  # plane basis (columns)
    ab = template @ E[:, :2]  # (6, 2) in-plane coordinates
    design = np.concatenate([ab, np.ones((ab.shape[0], 1))], axis=1)  # (6, 3)
    coef, *_ = np.linalg.lstsq(design, offsets_m.transpose(1, 0, 2).reshape(6, -1), rcond=None)
    A = coef[:2].reshape(2, -1, 2).transpose(1, 2, 0)  # (N, 2 image rows, 2 plane axes)
    sigma1 = np.linalg.svd(A, compute_uv=False)[:, 0]
    Bm = A / np.maximum(sigma1, EPS)[:, None, None]
    gap = np.eye(2) - np.einsum("nki,nkj->nij", Bm, Bm)  # ζ ζᵀ, rank one
    w, v = np.linalg.eigh(gap)
    zeta = np.sqrt(np.maximum(w[:, 1], 0.0))[:, None] * v[:, :, 1]  # (N, 2)
    out = np.empty((A.shape[0], 2, 3, 3))
    for c, sign in enumerate((1.0, -1.0)):
        c1 = np.concatenate([Bm[:, :, 0], sign * zeta[:, :1]], axis=1)
        c2 = np.concatenate([Bm[:, :, 1], sign * zeta[:, 1:]], axis=1)
        c1 = direction(c1)
        c2 = direction(c2 - np.sum(c2 * c1, axis=-1, keepdims=True) * c1)
        R_plane = np.stack([c1, c2, np.cross(c1, c2)], axis=-1)
        out[:, c] = R_plane @ E.T
    return out


def _skew(v: FloatArray) -> FloatArray:
    o = np.zeros(v.shape[:-1])
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([o, -z, y, z, o, -x, -y, x, o], axis=-1).reshape(*v.shape, 3)


def _rodrigues(w: FloatArray) -> FloatArray:
    theta = np.linalg.norm(w, axis=-1)[..., None, None]
    W = _skew(w)
    small = theta < 1e-9
    safe = np.where(small, 1.0, theta)
    A = np.where(small, 1.0, np.sin(safe) / safe)
    Bc = np.where(small, 0.5, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + A * W + Bc * (W @ W)


def refine_palm(
    R: FloatArray, wrist: FloatArray, template: FloatArray, pixels: FloatArray, K: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Gauss-Newton on the perspective reprojection of ``wrist + k R template``.

    ``R`` (N, 3, 3) starts, ``wrist`` (N, 3) [m] fixed, ``template`` (6, 3) [m],
    ``pixels`` (N, 6, 2). Returns the rotations (N, 3, 3), scales k (N,) and RMS errors
    [px] (N,)."""
    f = np.array([K[0, 0], K[1, 1]])
    c = K[:2, 2]
    N = R.shape[0]
    logk = np.zeros(N)
    lam = np.full(N, 1e-3)

    def residual(Rm: FloatArray, lk: FloatArray) -> tuple[FloatArray, FloatArray]:
        local = np.exp(lk)[:, None, None] * np.einsum("nij,pj->npi", Rm, template)
        X = wrist[:, None] + local
        r = f * X[..., :2] / X[..., 2:3] + c - pixels
        return r, local

    r, local = residual(R, logk)
    err = np.sum(r**2, axis=(1, 2))
    for _ in range(PALM_GN_ITERATIONS):
        X = wrist[:, None] + local
        Zc = X[..., 2]
        Jp = np.zeros((N, 6, 2, 3))
        Jp[..., 0, 0] = f[0] / Zc
        Jp[..., 1, 1] = f[1] / Zc
        Jp[..., 0, 2] = -f[0] * X[..., 0] / Zc**2
        Jp[..., 1, 2] = -f[1] * X[..., 1] / Zc**2
        # d(local)/dω = −[local]× for R ← exp(ω) R; d(local)/d log k = local.
        J = np.concatenate(
            [
                np.einsum("npkj,npji->npki", Jp, -_skew(local)),
                np.einsum("npkj,npj->npk", Jp, local)[..., None],
            ],
            axis=-1,
        ).reshape(N, 12, 4)
        g = np.einsum("nri,nr->ni", J, r.reshape(N, 12))
        H = np.einsum("nri,nrj->nij", J, J)
        step = np.linalg.solve(H + lam[:, None, None] * np.eye(4), -g[..., None])[..., 0]
        R_new = _rodrigues(step[:, :3]) @ R
        lk_new = np.clip(logk + step[:, 3], -LOG_SCALE_LIMIT, LOG_SCALE_LIMIT)
        r_new, local_new = residual(R_new, lk_new)
        err_new = np.sum(r_new**2, axis=(1, 2))
        better = np.isfinite(err_new) & (err_new < err)
        R = np.where(better[:, None, None], R_new, R)
        logk = np.where(better, lk_new, logk)
        r = np.where(better[:, None, None], r_new, r)
        local = np.where(better[:, None, None], local_new, local)
        err = np.where(better, err_new, err)
        lam = np.where(better, lam * 0.3, lam * 10.0)
    return R, np.exp(logk), np.sqrt(err / 6.0)


def apparent_scale(offsets_px: FloatArray, template: FloatArray) -> FloatArray:
    """(N,) the palm's in-plane scale [px/m]: the larger singular value of the affine map
    from the template's plane to the image (a plane always keeps one direction unshortened)."""
    centred = template - template.mean(axis=0)
    _, _, Vt = np.linalg.svd(centred)
    ab = template @ Vt[:2].T
    design = np.concatenate([ab, np.ones((ab.shape[0], 1))], axis=1)
    coef, *_ = np.linalg.lstsq(design, offsets_px.transpose(1, 0, 2).reshape(6, -1), rcond=None)
    A = coef[:2].reshape(2, -1, 2).transpose(1, 2, 0)
    return np.linalg.svd(A, compute_uv=False)[:, 0]
