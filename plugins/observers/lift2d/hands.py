"""Lifting the hands: the palm posed at the body wrist's depth (or at the depth its own
size implies), its two tilts chosen over time, the fingers chained from the knuckles with
flexion toward the palm; and the depth a hand's apparent size implies."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from retarget_framework.errors import InputError
from retarget_framework.temporal import gaussian_smooth_valid
from retarget_framework.types import (
    HAND_INDEX,
    HAND_LITTLE,
    HAND_MIDDLE,
    HAND_RING,
    HAND_THUMB,
    N_HAND_LANDMARKS,
    N_HANDS,
    SIDES,
    BoolArray,
    FloatArray,
)
from retarget_plugins.human.rig.shape import RigShape
from retarget_plugins.observers.lift2d.geometry import (
    EPS,
    FLEXION_SIGMA_RAD,
    MIN_KEYPOINT_CONF,
    direction,
    hinge,
    ray_sphere,
    rays,
)
from retarget_plugins.observers.lift2d.palm import (
    PALM_POINTS,
    HandModel,
    apparent_scale,
    palm_candidates,
    refine_palm,
)
from retarget_plugins.observers.lift2d.viterbi import viterbi

__all__ = ["LiftedHands", "hand_size_depth", "lift_hands"]

# Continuity: a hand point may move this fast relative to the wrist before a switch of
# candidates costs one unit [m/s] (the body's points: :data:`.body.MOVE_SIGMA_M_S`).
HAND_MOVE_SIGMA_M_S = 1.5
# Hand priors: wrist range about the forearm; finger flexion ranges (rest = 0).
WRIST_SIGMA_RAD = 0.8
FINGER_FLEXION_RAD = (-0.35, 1.9)  # hyperextension .. full flexion of a long finger
FINGER_LATERAL_SIGMA_RAD = (0.35, 0.15, 0.15)  # MCP splay, PIP, DIP out of plane
THUMB_FLEXION_RAD = (-0.6, 1.6)
THUMB_LATERAL_SIGMA_RAD = 0.7
PALM_PX_SIGMA = 3.0  # expected palm keypoint error [px], weighs the palm pose candidates
HAND_SCALE_RANGE = (0.8, 1.25)  # a hand's size relative to the prior hand
HAND_SCALE_SMOOTHING_S = 0.2  # σ of the smoothing of the per-frame apparent hand size [s]
_LONG_FINGERS = (HAND_INDEX, HAND_MIDDLE, HAND_RING, HAND_LITTLE)


@dataclass(frozen=True)
class LiftedHands:
    """Lifted hands, (T, 2, 21, 3) OpenPose order, camera axes [m].

    Attributes:
        points_3d: in the camera, NaN where not lifted.
        local_3d: the same relative to the wrist (landmark 0).
        lifted: (T, 2) the hand was lifted in this frame.
        scale: (2,) each hand's size relative to the rig's average hand (median of its
            apparent size at the body wrist's depth), NaN for a hand never lifted.
        notes: what the report should say.
    """

    points_3d: FloatArray
    local_3d: FloatArray
    lifted: BoolArray
    scale: FloatArray
    notes: tuple[str, ...]


def lift_hands(
    hand_2d: FloatArray,
    hand_conf: FloatArray,
    present: BoolArray,
    K: FloatArray,
    fps: float,
    wrist_depth_m: FloatArray,
    forearm_dir: FloatArray,
    shape: RigShape | None = None,
) -> LiftedHands:
    """Lift (T, 2, 21, 2) hand keypoints [px] to camera 3D [m] (the package docstring).

    Args:
        hand_2d: (T, 2, 21, 2) per side (0 left, 1 right), NaN where missing.
        hand_conf: (T, 2, 21) per-point confidence; a finger point below
            :data:`MIN_KEYPOINT_CONF` continues its finger straight.
        present: (T, 2) the hand is seen (its six palm points are needed to lift it).
        K: (3, 3) camera [px].
        fps: frame rate [frames/s] (time scale of continuity and smoothing).
        wrist_depth_m: (T, 2) depth of the body's wrist [m], NaN where unknown (the hand's
            own image size sets it there).
        forearm_dir: (T, 2, 3) unit elbow → wrist direction, camera axes, NaN where
            unknown (the wrist prior is then off).
        shape: the hand priors (default :meth:`RigShape.default`).
    """
    hand_2d = np.asarray(hand_2d, dtype=np.float64)
    T = hand_2d.shape[0]
    if hand_2d.shape != (T, N_HANDS, N_HAND_LANDMARKS, 2):
        raise InputError(f"lift_hands: hand_2d has shape {hand_2d.shape}, expected (T, 2, 21, 2)")
    if not (np.isfinite(fps) and fps > 0):
        raise InputError(f"lift_hands: fps must be a positive number, got {fps}")
    shape = shape or RigShape.default()
    conf = np.asarray(hand_conf, dtype=np.float64)
    point_ok = (conf >= MIN_KEYPOINT_CONF) & np.isfinite(hand_2d).all(axis=-1)
    palm_ok = np.asarray(present, dtype=bool) & point_ok[:, :, list(PALM_POINTS)].all(axis=-1)
    points = np.full((T, N_HANDS, N_HAND_LANDMARKS, 3), np.nan)
    scale = np.full(N_HANDS, np.nan)
    notes: list[str] = []
    for side in range(N_HANDS):
        frames = np.flatnonzero(palm_ok[:, side])
        if frames.size == 0:
            continue
        hand, s, rms = _lift_one_hand(
            hand_2d[:, side],
            point_ok[:, side],
            frames,
            K,
            fps,
            np.asarray(wrist_depth_m, dtype=np.float64)[:, side],
            np.asarray(forearm_dir, dtype=np.float64)[:, side],
            HandModel(shape, side),
        )
        points[frames, side] = hand
        scale[side] = s
        notes.append(
            f"lift2d: {SIDES[side]} hand lifted from 2D in {frames.size} frames (size "
            f"{s:.2f} of the average hand, median palm reprojection {np.median(rms):.1f} px)"
        )
    lifted = np.isfinite(points).all(axis=(2, 3))
    local = points - points[:, :, :1]
    return LiftedHands(points, local, lifted, scale, tuple(notes))


def _lift_one_hand(
    px_all: FloatArray,
    ok_all: BoolArray,
    frames: np.ndarray,
    K: FloatArray,
    fps: float,
    body_depth_all: FloatArray,
    forearm_all: FloatArray,
    model: HandModel,
) -> tuple[FloatArray, float, FloatArray]:
    """One side's lifted hands (N, 21, 3) [m] on ``frames`` (N,), its size relative to the
    prior, and the chosen palm poses' RMS reprojection errors (N,) [px]."""
    T = px_all.shape[0]
    N = frames.size
    f = float(np.sqrt(K[0, 0] * K[1, 1]))
    sigma_move = HAND_MOVE_SIGMA_M_S / fps
    px = px_all[frames]  # (N, 21, 2)
    ray = rays(px, K)
    palm_px = px[:, list(PALM_POINTS)]
    offsets = palm_px - palm_px[:, :1]
    # The wrist on its own ray, at the body wrist's depth, else at the depth the palm's
    # unshortened in-plane size implies for the average hand.
    body_depth = body_depth_all[frames]
    own_depth = f / np.maximum(apparent_scale(offsets, model.palm), EPS)
    wrist = ray[:, 0] * np.where(np.isfinite(body_depth), body_depth, own_depth)[:, None]
    starts = palm_candidates(offsets / f, model.palm)  # (N, 2, 3, 3)
    Rs = np.empty((N, 2, 3, 3))
    ks, rms = np.empty((N, 2)), np.empty((N, 2))
    for c in range(2):
        Rs[:, c], ks[:, c], rms[:, c] = refine_palm(starts[:, c], wrist, model.palm, palm_px, K)
    # Candidate costs: reprojection and the wrist's range about the forearm; continuity
    # of the wrist-relative palm points.
    forearm = forearm_all[frames]
    angle = np.arccos(np.clip(np.sum(Rs[:, :, :, 0] * forearm[:, None], axis=-1), -1.0, 1.0))
    cost = (rms / PALM_PX_SIGMA) ** 2 + np.where(
        np.isfinite(angle), (angle / WRIST_SIGMA_RAD) ** 2, 0.0
    )
    full_cost = np.zeros((T, 2))
    full_pts = np.full((T, 2, len(PALM_POINTS), 3), np.nan)
    full_cost[frames] = cost
    full_pts[frames] = np.einsum("ncij,pj->ncpi", Rs, model.palm)
    pick = viterbi(full_cost[None], full_pts[None], sigma_move)[0][frames]
    rows = np.arange(N)
    R, k, err = Rs[rows, pick], ks[rows, pick], rms[rows, pick]
    with_body = np.isfinite(body_depth)
    size = float(np.median(k[with_body])) if with_body.any() else 1.0
    size = float(np.clip(size, *HAND_SCALE_RANGE))
    # The apparent size per frame, smoothed (the fingers keep the palm's proportions).
    k_t = np.interp(np.arange(T), frames, k)
    k_s = gaussian_smooth_valid(k_t, HAND_SCALE_SMOOTHING_S * fps, np.ones(T, bool))[frames]
    palm_cam = wrist[:, None] + k_s[:, None, None] * np.einsum("nij,pj->npi", R, model.palm)
    hand = np.full((N, N_HAND_LANDMARKS, 3), np.nan)
    for j, p in enumerate(PALM_POINTS):  # on their own rays: they reproject exactly
        hand[:, p] = ray[:, p] * palm_cam[:, j, 2:3]
    distal, palmar = R[:, :, 0], R[:, :, 2]
    thumb_rest = np.einsum("nij,j->ni", R, model.thumb_rest)
    thumb_flex = np.einsum("nij,j->ni", R, model.thumb_flex)
    thumb_flex = direction(
        thumb_flex - np.sum(thumb_flex * thumb_rest, -1, keepdims=True) * thumb_rest
    )
    ok = ok_all[frames]
    chains = [
        _lift_finger(
            hand[:, ids[0]],
            ray[:, list(ids[1:])],
            ok[:, list(ids[1:])],
            k_s[:, None] * model.phalanges[finger],
            distal,
            palmar,
            FINGER_FLEXION_RAD,
            FINGER_LATERAL_SIGMA_RAD,
        )
        for finger, ids in enumerate(_LONG_FINGERS)
    ]
    chains.append(
        _lift_finger(
            hand[:, HAND_THUMB[0]],
            ray[:, list(HAND_THUMB[1:])],
            ok[:, list(HAND_THUMB[1:])],
            k_s[:, None] * model.thumb,
            thumb_rest,
            thumb_flex,
            THUMB_FLEXION_RAD,
            (THUMB_LATERAL_SIGMA_RAD,) * 3,
        )
    )
    # Every finger's roots over time at once (a batch of 5 chains).
    costs = np.zeros((len(chains), T, 8))
    pts = np.full((len(chains), T, 8, 3, 3), np.nan)
    for i, (c_cost, c_pts) in enumerate(chains):
        costs[i, frames] = c_cost
        pts[i, frames] = c_pts - wrist[:, None, None]
    best = viterbi(costs, pts, sigma_move)[:, frames]  # (5, N)
    for i, ids in enumerate((*_LONG_FINGERS, HAND_THUMB)):
        chosen = np.take_along_axis(chains[i][1], best[i][:, None, None, None], axis=1)[:, 0]
        hand[:, list(ids[1:])] = chosen
    return hand, size, err


def hand_size_depth(
    hand_2d: FloatArray, hand_conf: FloatArray, present: BoolArray, K: FloatArray,
    shape: RigShape | None = None,
) -> FloatArray:  # fmt: skip
    """(T, 2) the depth [m] at which the rig's average hand would appear as large as each
    hand in (T, 2, 21, 2) ``hand_2d`` [px] (its palm's unshortened in-plane size: a plane
    keeps one direction unshortened at any tilt), NaN where the hand is not ``present``
    (T, 2) or its palm points are less confident than :data:`MIN_KEYPOINT_CONF`."""
    shape = shape or RigShape.default()
    hand_2d = np.asarray(hand_2d, dtype=np.float64)
    out = np.full(hand_2d.shape[:2], np.nan)
    ok = np.asarray(present, dtype=bool) & (
        np.asarray(hand_conf)[:, :, list(PALM_POINTS)] >= MIN_KEYPOINT_CONF
    ).all(axis=-1)
    ok &= np.isfinite(hand_2d[:, :, list(PALM_POINTS)]).all(axis=(-1, -2))
    f = float(np.sqrt(K[0, 0] * K[1, 1]))
    for side in range(N_HANDS):
        rows = np.flatnonzero(ok[:, side])
        if rows.size:
            palm = hand_2d[rows, side][:, list(PALM_POINTS)]
            scale = apparent_scale(palm - palm[:, :1], HandModel(shape, side).palm)
            out[rows, side] = f / np.maximum(scale, EPS)
    return out


def _lift_finger(
    base: FloatArray,
    child_rays: FloatArray,
    child_ok: BoolArray,
    lengths: FloatArray,
    rest: FloatArray,
    normal: FloatArray,
    flexion_range: tuple[float, float],
    lateral_sigma: tuple[float, ...],
) -> tuple[FloatArray, FloatArray]:
    """The 8 root combinations of a 3-segment finger and their prior costs.

    ``base`` (N, 3) the finger's base [m], ``child_rays`` (N, 3, 3) its next three points'
    rays, ``child_ok`` (N, 3) which are seen (an unseen point continues the previous
    segment straight), ``lengths`` (N, 3) [m], ``rest`` (N, 3) the unit direction of the
    first segment at rest, ``normal`` (N, 3) the unit flexion direction (⊥ ``rest``).
    Returns costs (N, 8) and points (N, 8, 3, 3); bit i of a state (most significant
    first) picks segment i's farther root. Each segment's flexion is measured from the
    previous segment in the finger's flexion plane, which turns with the finger.
    """
    N = base.shape[0]
    pts = np.empty((N, 8, 3, 3))
    cost = np.zeros((N, 8))
    lo, hi = flexion_range
    for state in range(8):
        parent, prev, flex_dir = base, rest, normal
        for seg in range(3):
            bit = (state >> (2 - seg)) & 1
            roots, _ = ray_sphere(parent, child_rays[:, seg], lengths[:, seg])
            straight = parent + lengths[:, seg, None] * prev
            child = np.where(child_ok[:, seg, None], roots[:, bit], straight)
            v = direction(child - parent)
            flex = np.arctan2(np.sum(v * flex_dir, axis=-1), np.sum(v * prev, axis=-1))
            side = np.sum(v * np.cross(prev, flex_dir), axis=-1)
            cost[:, state] += hinge((lo - flex) / FLEXION_SIGMA_RAD)
            cost[:, state] += hinge((flex - hi) / FLEXION_SIGMA_RAD)
            cost[:, state] += (np.arcsin(np.clip(side, -1.0, 1.0)) / lateral_sigma[seg]) ** 2
            pts[:, state, seg] = child
            # The next segment flexes about the same axis: its rest is this segment, its
            # flexion direction this one's turned by the flexion.
            axis = np.cross(prev, flex_dir)
            flex_dir = direction(np.cross(axis, v))
            parent, prev = child, v
    return np.nan_to_num(cost, nan=0.0), pts
