"""Reconstruction metrics of the paper's Table I (``reconstruction.*``) and, with ground
truth, errors against the true motion (``truth.*``).

- ``reconstruction.hand_2d_px_mean`` / ``_p95``: reprojection error [px] of the 2×21 hand
  landmarks against the hand tracker's 2D observations, confidence-weighted (the weights
  of the objective's hand term), over observed landmarks of valid frames;
- ``reconstruction.local_3d_mean`` / ``_p95``: distance between the reconstructed and the
  observed palm-normalised wrist-local hand (eq. 3) [palm scales], per landmark,
  weighted by the local-3D confidence;
- ``reconstruction.accel_mm_mean`` / ``_p95`` / ``_max``: norm of the second-order
  displacement ``P_{t+1} − 2 P_t + P_{t−1}`` of every hand landmark [mm/frame²] over
  triples of valid frames;
- ``truth.wrist_mm_mean``, ``truth.elbow_mm_mean``, ``truth.fingertip_mm_mean`` (the
  five tips), ``truth.hand_mm_mean`` (all 21): mean 3D distance to the true landmarks
  [mm], camera frame, over valid frames.

Undefined values are NaN with the reason (no hand observations, no ground truth).
"""

from __future__ import annotations

import numpy as np

from retarget_framework.geometry import project
from retarget_framework.temporal import normalised_local_hands
from retarget_framework.types import FloatArray, GroundTruth, HumanMotion, Observations

FINGERTIPS = (4, 8, 12, 16, 20)
M_TO_MM = 1000.0


def weighted_percentile(values: FloatArray, weights: FloatArray, q: float) -> float:
    """The ``q``-th percentile (0–100) of ``values`` under non-negative ``weights``
    (the smallest value whose cumulative weight reaches q % of the total)."""
    values, weights = np.ravel(values), np.ravel(weights)
    keep = weights > 0
    if not keep.any():
        return float("nan")
    order = np.argsort(values[keep])
    v, w = values[keep][order], weights[keep][order]
    cumulative = np.cumsum(w)
    return float(v[np.searchsorted(cumulative, q / 100.0 * cumulative[-1])])


def _weighted(values: FloatArray, weights: FloatArray) -> tuple[float, float]:
    keep = (weights > 0) & np.isfinite(values)
    if not keep.any():
        return float("nan"), float("nan")
    v, w = values[keep], weights[keep]
    return float(np.sum(v * w) / np.sum(w)), weighted_percentile(v, w, 95.0)


def hand_2d_errors(motion: HumanMotion, obs: Observations) -> tuple[FloatArray, FloatArray]:
    """(T, 2, 21) reprojection errors [px] and their weights (0 where unobserved)."""
    assert obs.hand_2d is not None
    err = np.linalg.norm(project(motion.hands, obs.intrinsics) - obs.hand_2d, axis=-1)
    conf = np.ones(err.shape) if obs.hand_2d_conf is None else obs.hand_2d_conf
    weight = np.where(np.isfinite(err), conf, 0.0) * obs.valid[:, None, None]
    return err, weight


def local_3d_residuals(motion: HumanMotion, obs: Observations) -> tuple[FloatArray, FloatArray]:
    """(T, 2, 21) normalised local-hand residuals [palm scales] and their weights."""
    assert obs.hand_local_3d is not None
    observed = normalised_local_hands(obs.hand_local_3d)
    res = np.linalg.norm(normalised_local_hands(motion.hands) - observed, axis=-1)
    conf = np.ones(res.shape[:2]) if obs.hand_local_conf is None else obs.hand_local_conf
    weight = np.where(np.isfinite(res), conf[..., None], 0.0) * obs.valid[:, None, None]
    return res, weight


def hand_accelerations_mm(motion: HumanMotion) -> FloatArray:
    """(n,) second-order displacement norms [mm/frame²] of the hand landmarks over every
    triple of consecutive valid frames."""
    h = motion.hands
    if motion.frames < 3:
        return np.zeros(0)
    d2 = np.linalg.norm(h[2:] - 2.0 * h[1:-1] + h[:-2], axis=-1) * M_TO_MM  # (T-2, 2, 21)
    v = motion.valid
    ok = v[2:] & v[1:-1] & v[:-2]
    return d2[ok].ravel()


def reconstruction_metrics(
    motion: HumanMotion, obs: Observations
) -> tuple[dict[str, float], dict[str, str]]:
    """``reconstruction.*`` metrics (module docstring) and the reasons of any NaN."""
    m: dict[str, float] = {}
    reasons: dict[str, str] = {}
    nan = float("nan")
    if obs.hand_2d is not None:
        m["reconstruction.hand_2d_px_mean"], m["reconstruction.hand_2d_px_p95"] = _weighted(
            *hand_2d_errors(motion, obs)
        )
    else:
        m["reconstruction.hand_2d_px_mean"] = m["reconstruction.hand_2d_px_p95"] = nan
    if not np.isfinite(m["reconstruction.hand_2d_px_mean"]):
        for key in ("reconstruction.hand_2d_px_mean", "reconstruction.hand_2d_px_p95"):
            reasons[key] = "no hand 2D observation in any valid frame"
    if obs.hand_local_3d is not None:
        m["reconstruction.local_3d_mean"], m["reconstruction.local_3d_p95"] = _weighted(
            *local_3d_residuals(motion, obs)
        )
    else:
        m["reconstruction.local_3d_mean"] = m["reconstruction.local_3d_p95"] = nan
    if not np.isfinite(m["reconstruction.local_3d_mean"]):
        for key in ("reconstruction.local_3d_mean", "reconstruction.local_3d_p95"):
            reasons[key] = "no wrist-local 3D hand observation in any valid frame"
    acc = hand_accelerations_mm(motion)
    if acc.size:
        m["reconstruction.accel_mm_mean"] = float(acc.mean())
        m["reconstruction.accel_mm_p95"] = float(np.percentile(acc, 95))
        m["reconstruction.accel_mm_max"] = float(acc.max())
    else:
        for key in ("mean", "p95", "max"):
            m[f"reconstruction.accel_mm_{key}"] = nan
            reasons[f"reconstruction.accel_mm_{key}"] = "fewer than 3 consecutive valid frames"
    return m, reasons


TRUTH_KEYS = (
    "truth.wrist_mm_mean",
    "truth.elbow_mm_mean",
    "truth.fingertip_mm_mean",
    "truth.hand_mm_mean",
)


def truth_metrics(
    motion: HumanMotion, truth: GroundTruth | None
) -> tuple[dict[str, float], dict[str, str]]:
    """``truth.*`` 3D landmark errors [mm] against the true motion (module docstring)."""
    if truth is None:
        reason = "no ground truth (only the demo observer knows the true motion)"
        return dict.fromkeys(TRUTH_KEYS, float("nan")), dict.fromkeys(TRUTH_KEYS, reason)
    t = truth.motion
    if t.frames != motion.frames:
        reason = f"ground truth has {t.frames} frames, the reconstruction {motion.frames}"
        return dict.fromkeys(TRUTH_KEYS, float("nan")), dict.fromkeys(TRUTH_KEYS, reason)
    ok = motion.valid & t.valid
    if not ok.any():
        reason = "no frame is valid in both the reconstruction and the ground truth"
        return dict.fromkeys(TRUTH_KEYS, float("nan")), dict.fromkeys(TRUTH_KEYS, reason)

    def mean_mm(a: FloatArray, b: FloatArray) -> float:
        return float(np.linalg.norm(a[ok] - b[ok], axis=-1).mean() * M_TO_MM)

    tips = list(FINGERTIPS)
    return {
        "truth.wrist_mm_mean": mean_mm(motion.wrists, t.wrists),
        "truth.elbow_mm_mean": mean_mm(motion.elbows, t.elbows),
        "truth.fingertip_mm_mean": mean_mm(motion.hands[:, :, tips], t.hands[:, :, tips]),
        "truth.hand_mm_mean": mean_mm(motion.hands, t.hands),
    }, {}
