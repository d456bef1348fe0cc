"""Frame-wise 3D from 2D keypoints alone: the initialisation of 2D-only pose files.

COCO-WholeBody (MMPose), OpenPose and the reduced Holistic layouts carry pixels and
confidences, no depth. The reconstructions need a frame-wise 3D estimate to start from
(``Observations.init_body_3d`` / ``init_hand_3d`` / ``hand_local_3d``); this module lifts
one from the 2D keypoints with the human model's shape and pose priors and the camera
(the default focal rule of the observers, :func:`~.video.default_intrinsics`):

- **Every lifted point lies on its keypoint's ray** (it reprojects exactly); what is
  estimated is its depth. A child keypoint at a segment's length from its placed parent
  has two depths, nearer or farther than the parent (a ray–sphere intersection,
  :func:`ray_sphere`), one where the projection is as long as the segment.
- **Known segment lengths** — the rig's average adult (:meth:`RigShape.default`:
  shoulders 0.38 m apart, upper arm 0.30 m, forearm 0.25 m, its hand; hip line 0.50 m
  below the shoulders). Size and depth are one unknown under a pinhole camera (a smaller
  person nearer gives the same image): the shoulder width fixes the depth of every frame
  (10th percentile over a 2 s window of the depth at which the shoulder line would face
  the camera: a person faces it at least now and then), the other lengths are relative.
- **Bone-length consistency across frames**: a segment is at least as long as its
  projection in every frame, so its length is the prior or, where the sequence projects
  it longer (90th percentile), that. Proportions are one per sequence: the person's size
  relative to the prior shoulder width (which scales every depth), the arms' and the
  torso's length relative to it, each searched on a grid and costing
  ``(log ratio / 8 %)²`` against the prior, chosen by how probable they make the whole
  sequence (its frames' pose priors below) — e.g. a clip whose hands look too large for
  the shoulders' depth is a person with narrow shoulders standing nearer.
- **Each segment's depth** is the most probable one on each side of its parent's depth
  (:func:`segment_candidates`): the segment's length about the sequence's (a few % for
  where a keypoint sits on a joint, plus keypoint noise) times a pose prior. Where the
  length cannot tell — a segment nearly perpendicular to its ray, whose out-of-plane
  angle is the acos of a length ratio near 1, so that 5 % of length error is 18° — the
  prior decides instead of the noise.
- **Pose priors** (in the lifted torso's axes): the torso's yaw near facing the camera,
  its lean toward the camera (15°: cameras film signers from about head height; the
  lean of a torso within ~20° of the image plane is not observable from its length),
  upper arms and forearms reaching forward, elbows and wrists not behind the frontal
  plane, the elbow bending forward and within its range, **hands outside the body** (in
  front of the chest and the face), and each **hand's apparent size**: an average hand
  that large lies at a known depth (:func:`hand_size_depth`), which the wrist should be
  near.
- **The two candidates of every segment are chosen over time** by a Viterbi pass
  (:func:`viterbi`) over each chain's combinations — the shoulders' yaw sign with the
  nose (the head faces where the chest does), the hips' lean, per arm the elbow's and the
  wrist's, per hand the palm's tilt and every finger's three segments: switching costs
  the squared jump of the points (:data:`MOVE_SIGMA_M_S`), nothing where the two
  candidates meet (a segment crossing the image plane).
- **Hands**: the rigid palm of the rig's hand (wrist, thumb base, four knuckles) is
  posed by perspective-n-point on its six keypoints with the wrist on its ray at the
  body wrist's depth (a planar shape seen nearly in weak perspective has two poses
  mirrored in tilt: both are refined by Gauss-Newton and the priors choose: reprojection,
  the wrist's range about the lifted forearm, continuity); the fingers are chained from
  the knuckles like the arms, with flexion toward the palm within each joint's range. A
  hand without a body wrist takes its depth from its own size.

Assumptions and where it fails:

- the person is roughly upright (the image not rotated), faces the camera at least once
  every ~2 s, and the camera is about level with the chest or above it; a torso turned
  *throughout* a clip reads as facing it (narrower shoulders, nearer), its yaw lost; a
  person leaning away from the camera or lying down is lifted leaning toward it;
- proportions differ between people: a segment within ~20° of the image plane has its
  out-of-plane angle from the priors, not the image; arms reaching straight at the
  camera are well determined, arms hanging at the sides are not;
- the priors pick the common branch (elbows and hands in front, fingers flexing toward
  the palm): a hand behind the back or a hyperextended finger is lifted mirrored;
- arm keypoints missing for a while are bridged in time, and an arm never seen hangs
  relaxed; frames without both shoulders have no body (NaN); a hand needs its six palm
  points; hips are NaN where unseen;
- measured on the demo's true motion projected through its camera (16 sequences,
  exact 2D): upper arm 2.1°, forearm 4.3° mean error against the truth; with 2 px of
  keypoint noise 10.5° and 8.1°. On the real football clip (MMPose 2D) against the same
  clip's MediaPipe world landmarks, see the README.

The lift belongs to the observers, not to a human model: it turns 2D evidence into the
frame-wise 3D estimate any 3D-capable source would give, independent of the ``human=``
choice, so the ``framewise`` and ``late_fusion`` baselines (which use no human model) run
on it too. Its anthropometric prior is the rig's average adult.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from retarget_framework.errors import InputError
from retarget_framework.geometry import project, unit
from retarget_framework.temporal import bridge_gaps, gaussian_smooth_valid
from retarget_framework.types import (
    BODY_KEYPOINTS,
    HAND_INDEX,
    HAND_LITTLE,
    HAND_MIDDLE,
    HAND_RING,
    HAND_THUMB,
    HAND_WRIST,
    N_BODY,
    N_HAND_LANDMARKS,
    N_HANDS,
    BoolArray,
    FloatArray,
)
from retarget_plugins.human.rig.shape import (
    THUMB1_FLEXION_DIRECTION,
    THUMB1_REST_DIRECTION,
    RigShape,
)

__all__ = [
    "LiftedBody",
    "LiftedHands",
    "back_project",
    "hand_size_depth",
    "lift_body",
    "lift_hands",
    "ray_sphere",
    "rays",
    "viterbi",
]

MIN_KEYPOINT_CONF = 0.2  # keypoints less confident than this are not lifted
SEGMENT_GRID = 49  # depth candidates per branch of a segment (step 2.5 % of its length)
SEGMENT_REACH = 1.2  # ...out to this many segment lengths from the ray's nearest point
# Per-frame uncertainty of a segment's length: where a keypoint sits on the joint varies
# by a few % of the segment; keypoint noise adds KEYPOINT_SIGMA_PX.
LENGTH_SIGMA = 0.025  # one frame's bone length about the sequence's (keypoint placement)
BODY_SMOOTHING_S = 0.067  # σ of the temporal smoothing of the body keypoints [s]
KEYPOINT_SIGMA_PX = 2.0
# Root depth: low quantile of the per-frame facing bound over a window, then smoothed.
DEPTH_WINDOW_S = 1.0  # half-width of the window [s]
DEPTH_QUANTILE = 0.1
DEPTH_SMOOTHING_S = 0.25  # σ of the Gaussian smoothing of the root depth [s]
LENGTH_QUANTILE = 0.9  # of a segment's projected lengths, for bone-length consistency
LENGTH_MAX_RATIO = 1.25  # a segment is at most this many times its prior length
# Nose relative to the shoulder midpoint in torso axes (X left, Y up, Z forward) [m].
NOSE_TORSO_M = np.array([0.0, 0.22, 0.10])
NOSE_SIGMA_M = 0.04  # spread of the nose about that place (head turns) [m]
# Continuity: a point may move this fast before a root switch costs one unit [m/s].
MOVE_SIGMA_M_S = 3.0
HAND_MOVE_SIGMA_M_S = 1.5  # the same for hand points relative to the wrist [m/s]
# Arm priors, in units of the segment's length along the torso's forward axis (its
# forward component: 0.3 is 17°): signing and grasping hold the elbows a little and the
# forearms well in front of the frontal plane (the demo's 16 sequences: upper arm 12°,
# forearm 28° on average; MediaPipe's world landmarks of the three real signing clips in
# ../shared/data: 27-46° and 46-50°); how far behind the frontal plane an elbow (or the
# wrist, or the bent forearm) goes before it costs one unit.
UPPER_FORWARD = 0.3
FOREARM_FORWARD = 0.55
FORWARD_SIGMA = 0.4
BEHIND_SIGMA = 0.25
YAW_SIGMA = 0.5  # sin of the torso's yaw from facing the camera (30° costs one unit)
# Torso: the hip line lies this far below the shoulder line [m] (an adult of the rig's
# shoulder width). Its projection cannot tell a lean below ~20° (acos of a length ratio
# known to a few %): the lean takes the prior there. Cameras film signers from about head
# height, so the torso leans toward the camera: MediaPipe's metric world landmarks of the
# three real signing clips in ../shared/data lean 15°, 19° and 20° (medians).
TORSO_LENGTH_M = 0.50
LEAN_DEG = 15.0
LEAN_SIGMA_DEG = 10.0
# Hands stay outside the body: the chest's and the face's front surface lies
# BODY_FRONT_M in front of the shoulder line (chest depth plus a wrist's half-thickness),
# over CHEST_HALF_WIDTH of the shoulder width and the torso's height; the head over
# HEAD_HALF_WIDTH_M and HEAD_HEIGHT_M above the shoulders. Points more than BODY_BACK_M
# behind the shoulder line are behind the body (a hand behind the back), not inside it.
BODY_FRONT_M = 0.12
BODY_BACK_M = 0.12
BODY_SURFACE_SIGMA_M = 0.03
CHEST_HALF_WIDTH = 0.4
HEAD_HALF_WIDTH_M = 0.09
HEAD_HEIGHT_M = 0.30
# Per-sequence proportions: each arm segment's length relative to its prior, tried from
# this grid (never below the segment's longest projection), costing ((log ratio to the
# prior) / PROPORTION_SIGMA)² each: adult segment lengths relative to the shoulder width
# vary by ~8 %.
SEGMENT_SCALES = tuple(np.round(np.arange(0.85, 1.251, 0.05), 3))
TORSO_SCALES = tuple(np.round(np.arange(1.0, 1.201, 0.02), 3))
# The person's size relative to the prior shoulder width: depths and every length scale
# with it; only the hands' apparent size and the proportion priors tell.
BODY_SCALES = tuple(np.round(np.arange(0.8, 1.101, 0.05), 3))
PROPORTION_SIGMA = 0.08
SEARCH_FRAMES = 60  # frames the proportion searches evaluate (evenly spread)
# A hand's apparent size gives its wrist's depth to this fraction (hand sizes vary by
# ~7 % once the body's size is fixed; the palm fit adds a few %).
HAND_DEPTH_SIGMA = 0.06
ELBOW_MAX_FLEXION_RAD = 2.6  # the rig's elbow_bend limit
FLEXION_SIGMA_RAD = 0.15  # beyond a joint range, this much costs one unit
# Hand priors: wrist range about the forearm; finger flexion ranges (rest = 0).
WRIST_SIGMA_RAD = 0.8
FINGER_FLEXION_RAD = (-0.35, 1.9)  # hyperextension .. full flexion of a long finger
FINGER_LATERAL_SIGMA_RAD = (0.35, 0.15, 0.15)  # MCP splay, PIP, DIP out of plane
THUMB_FLEXION_RAD = (-0.6, 1.6)
THUMB_LATERAL_SIGMA_RAD = 0.7
VITERBI_CHUNK = 256  # frames whose transition costs are formed at once (bounds memory)
PALM_PX_SIGMA = 3.0  # expected palm keypoint error [px], weighs the palm pose candidates
PALM_GN_ITERATIONS = 12
LOG_SCALE_LIMIT = 3.0  # a palm's apparent size stays within e^±3 of the prior's
HAND_SCALE_RANGE = (0.8, 1.25)  # a hand's size relative to the prior hand
HAND_SCALE_SMOOTHING_S = 0.2  # σ of the smoothing of the per-frame apparent hand size [s]
PALM_POINTS = (
    HAND_WRIST,
    HAND_THUMB[0],
    HAND_INDEX[0],
    HAND_MIDDLE[0],
    HAND_RING[0],
    HAND_LITTLE[0],
)
_LONG_FINGERS = (HAND_INDEX, HAND_MIDDLE, HAND_RING, HAND_LITTLE)
_KP = {name: i for i, name in enumerate(BODY_KEYPOINTS)}
_SIDE_NAMES = ("left", "right")
_EPS = 1e-12
# Directions in this module are NaN where undefined (a zero or non-finite vector).
_direction = functools.partial(unit, min_norm=_EPS, undefined=np.nan)


# --------------------------------------------------------------------------- geometry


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
    u = _direction(np.broadcast_to(ray, (*batch, 3)))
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


def viterbi(cost: FloatArray, points: FloatArray, sigma: float) -> np.ndarray:
    """Best state per frame of a batch of binary-choice chains over time.

    Args:
        cost: (B, T, S) prior cost of each state (NaN or inf are not allowed: use a
            large finite cost for an implausible state).
        points: (B, T, S, P, 3) the points each state places [m]; a point NaN in either
            of two consecutive frames adds no transition cost.
        sigma: the displacement between consecutive frames that costs one unit [m].

    Returns:
        (B, T) state indices minimising ``Σ_t cost + Σ_t |Δ points|² / sigma²``; ties go
        to the lower state index.
    """
    B, T, S = cost.shape
    if T == 0:
        return np.zeros((B, 0), dtype=np.int64)
    acc = cost[:, 0].copy()
    back = np.zeros((B, T, S), dtype=np.int64)
    for start in range(1, T, VITERBI_CHUNK):
        stop = min(start + VITERBI_CHUNK, T)
        jumps = _jumps(points[:, start - 1 : stop], sigma)  # (B, stop - start, S_prev, S)
        for i, t in enumerate(range(start, stop)):
            total = acc[:, :, None] + jumps[:, i]
            back[:, t] = np.argmin(total, axis=1)
            acc = np.min(total, axis=1) + cost[:, t]
    path = np.zeros((B, T), dtype=np.int64)
    path[:, -1] = np.argmin(acc, axis=1)
    rows = np.arange(B)
    for t in range(T - 1, 0, -1):
        path[:, t - 1] = back[rows, t, path[:, t]]
    return path


def _jumps(points: FloatArray, sigma: float) -> FloatArray:
    """(B, n − 1, S, S) squared displacements / sigma² between consecutive frames of
    (B, n, S, P, 3) points, previous state first; NaN points add nothing."""
    step = points[:, 1:, None, :] - points[:, :-1, :, None]  # (B, n-1, S_prev, S, P, 3)
    return np.sum(np.where(np.isfinite(step), step, 0.0) ** 2, axis=(-1, -2)) / sigma**2


def path_cost(cost: FloatArray, points: FloatArray, sigma: float, path: np.ndarray) -> FloatArray:
    """(B,) the objective :func:`viterbi` minimises, of the state sequences ``path`` (B, T)."""
    B, T, _ = cost.shape
    rows = np.arange(B)[:, None]
    total = np.take_along_axis(cost, path[..., None], axis=2)[..., 0].sum(axis=1)
    if T > 1:
        chosen = points[rows, np.arange(T)[None], path]  # (B, T, P, 3)
        step = np.diff(chosen, axis=1)
        total = (
            total + np.sum(np.where(np.isfinite(step), step, 0.0) ** 2, axis=(1, 2, 3)) / sigma**2
        )
    return total


def _running_quantile(x: FloatArray, half_width: int, q: float) -> FloatArray:
    """(T,) q-quantile of the finite values of ``x`` (T,) within ±``half_width`` frames
    (NaN where the window holds none)."""
    T = x.shape[0]
    padded = np.concatenate([np.full(half_width, np.nan), x, np.full(half_width, np.nan)])
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * half_width + 1)[:T]
    out = np.full(T, np.nan)
    some = np.isfinite(windows).any(axis=1)
    if some.any():
        out[some] = np.nanquantile(windows[some], q, axis=1)
    return out


def _hinge(x: FloatArray) -> FloatArray:
    return np.maximum(x, 0.0) ** 2


# ------------------------------------------------------------------------------- body


@dataclass(frozen=True)
class LiftedBody:
    """A lifted body: (T, K, 3) keypoints in :data:`BODY_KEYPOINTS` order, camera [m].

    Attributes:
        body_3d: (T, K, 3) NaN where not lifted (no shoulders in the frame, hips or nose
            unseen).
        root_depth_m: (T,) depth of the shoulder midpoint [m], NaN without shoulders.
        lengths_m: the segment lengths used [m] (shoulder width, upper arm, forearm).
        notes: what the report should say about the lift.
    """

    body_3d: FloatArray
    root_depth_m: FloatArray
    lengths_m: dict[str, float]
    notes: tuple[str, ...]


def _projected_length(parent: FloatArray, child_ray: FloatArray, ok: BoolArray) -> float:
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


def _consistent_length(prior: float, projected: float) -> float:
    """The prior length, or the projected lower bound where longer (capped)."""
    if not np.isfinite(projected):
        return prior
    return float(np.clip(projected, prior, LENGTH_MAX_RATIO * prior))


def lift_body(
    body_2d: FloatArray,
    body_conf: FloatArray,
    K: FloatArray,
    fps: float,
    shape: RigShape | None = None,
    min_conf: float = MIN_KEYPOINT_CONF,
    hand_depth_m: FloatArray | None = None,
) -> LiftedBody:
    """Lift (T, K, 2) body keypoints [px] with (T, K) confidences to camera 3D [m].

    ``K`` (3, 3) is the camera (principal point and focal lengths [px]); ``fps`` sets the
    time scales of the depth window and of continuity; ``shape`` gives the segment length
    priors (default :meth:`RigShape.default`); ``hand_depth_m`` (T, 2), where given, the
    depth at which an average hand would appear as large as each wrist's hand
    (:func:`hand_size_depth`), NaN where unseen. See the module docstring for the method.
    """
    body_2d = np.asarray(body_2d, dtype=np.float64)
    T = body_2d.shape[0]
    if body_2d.shape != (T, N_BODY, 2) or np.shape(body_conf) != (T, N_BODY):
        raise InputError(
            f"lift_body: body_2d has shape {body_2d.shape} and body_conf {np.shape(body_conf)}; "
            f"expected (T, {N_BODY}, 2) and (T, {N_BODY})"
        )
    if not (np.isfinite(fps) and fps > 0):
        raise InputError(f"lift_body: fps must be a positive number, got {fps}")
    shape = shape or RigShape.default()
    seen = (np.asarray(body_conf) >= min_conf) & np.isfinite(body_2d).all(axis=-1)
    # Keypoint noise is independent per frame, the body's motion is not: the lift works on
    # keypoints smoothed over BODY_SMOOTHING_S (the out-of-plane angle of a segment near
    # the image plane amplifies a few pixels of noise into tens of degrees).
    smooth = np.nan_to_num(body_2d).copy()
    for k in range(N_BODY):
        if seen[:, k].any():
            smooth[:, k] = gaussian_smooth_valid(smooth[:, k], BODY_SMOOTHING_S * fps, seen[:, k])
    d = np.where(seen[..., None], rays(smooth, K), np.nan)  # (T, K, 3)
    width = float(np.linalg.norm(shape.clavicle[0] - shape.clavicle[1]))
    out = np.full((T, N_BODY, 3), np.nan)
    notes: list[str] = []
    ls, rs = _KP["left_shoulder"], _KP["right_shoulder"]
    torso = seen[:, ls] & seen[:, rs]
    if not torso.any():
        notes.append("lift2d: no frame shows both shoulders: no body lifted")
        return LiftedBody(out, np.full(T, np.nan), {}, tuple(notes))
    f = float(np.sqrt(K[0, 0] * K[1, 1]))
    sigma_move = MOVE_SIGMA_M_S / fps

    # Root depth: the facing bound per frame, its low quantile over a window, smoothed.
    a = d[:, ls] + d[:, rs]
    b = d[:, ls] - d[:, rs]
    aa, ab, bb = (np.sum(u * v, axis=-1) for u, v in ((a, a), (a, b), (b, b)))
    with np.errstate(invalid="ignore", divide="ignore"):
        facing = width * np.sqrt(aa) / np.sqrt(np.maximum(aa * bb - ab**2, _EPS))
    facing[~torso] = np.nan
    window = max(1, round(DEPTH_WINDOW_S * fps))
    bound = _running_quantile(facing, window, DEPTH_QUANTILE)
    filled, _ = bridge_gaps(bound[:, None])
    z = gaussian_smooth_valid(filled[:, 0], DEPTH_SMOOTHING_S * fps, np.ones(T, bool))
    depth = np.where(torso, z, np.nan)
    noise_m = KEYPOINT_SIGMA_PX * z / f  # (T,) a keypoint's noise at the root depth [m]

    # Shoulders: L = (z + δ) d_L, R = (z − δ) d_R, of width |z b + δ a| ≈ width; the
    # most probable δ on each side of the facing one (the torso's yaw sign), with the
    # yaw prior, chosen by the nose and continuity.
    sigma_w = np.hypot(LENGTH_SIGMA * width, np.sqrt(2.0) * noise_m)
    delta0 = -z * ab / aa  # the facing δ (the shortest shoulder line at this depth)
    grid = np.linspace(0.0, 0.5 * width, SEGMENT_GRID)
    deltas = np.empty((T, 2))
    for branch, sign in enumerate((-1.0, 1.0)):
        cand = delta0[:, None] + sign * grid  # (T, G)
        w = np.sqrt((z**2 * bb)[:, None] + 2 * (z * ab)[:, None] * cand + aa[:, None] * cand**2)
        cost = ((w - width) / sigma_w[:, None]) ** 2 + (2 * cand / width / YAW_SIGMA) ** 2
        cost = np.where(np.isfinite(cost), cost, np.inf)
        deltas[:, branch] = np.take_along_axis(cand, np.argmin(cost, axis=1)[:, None], 1)[:, 0]
    left = (z[:, None] + deltas)[..., None] * d[:, None, ls]  # (T, 2 yaw states, 3)
    right = (z[:, None] - deltas)[..., None] * d[:, None, rs]
    mid = 0.5 * (left + right)
    nose = _KP["nose"]
    nose_cost = np.zeros((T, 2))
    if seen[:, nose].any():
        # Along the image shoulder line, the nose's sideways offset says which way the
        # chest (and, by the prior, the face) points. The camera's vertical stands in
        # for the spine here: the lean hardly moves the nose sideways.
        X = _direction(left - right)
        camera_up = np.array([0.0, -1.0, 0.0])
        Y = _direction(camera_up - np.sum(camera_up * X, axis=-1, keepdims=True) * X)
        Zf = np.cross(X, Y)
        nose_pred = mid + NOSE_TORSO_M[1] * Y + NOSE_TORSO_M[2] * Zf  # (T, 2, 3)
        line = _direction(body_2d[:, ls] - body_2d[:, rs])
        offset = np.sum((project(nose_pred, K) - body_2d[:, None, nose]) * line[:, None], -1)
        sigma_px = NOSE_SIGMA_M * f / z
        nose_cost = np.where(seen[:, nose, None], (offset / sigma_px[:, None]) ** 2, 0.0)
    nose_cost = np.where(torso[:, None], np.nan_to_num(nose_cost), 0.0)
    sh_pts = np.where(torso[:, None, None, None], np.stack([left, right], axis=2), np.nan)
    yaw = viterbi(nose_cost[None], sh_pts[None], sigma_move)[0]
    pick = np.arange(T)
    out[:, ls], out[:, rs] = left[pick, yaw], right[pick, yaw]
    shoulder_mid = mid[pick, yaw]
    Xs = _direction(out[:, ls] - out[:, rs])
    turn_deg = np.degrees(np.arcsin(np.clip(2 * np.abs(deltas[pick, yaw]) / width, 0, 1)))

    # Hips: the hip midpoint on its ray at the torso's length below the shoulder
    # midpoint, leaning by the prior where its projection cannot tell.
    hips = (_KP["left_hip"], _KP["right_hip"])
    hip_seen = torso & seen[:, hips[0]] & seen[:, hips[1]]
    Ys = np.broadcast_to(np.array([0.0, -1.0, 0.0]), (T, 3)).copy()
    lean_deg = np.full(T, np.nan)
    torso_len = TORSO_LENGTH_M
    if hip_seen.any():
        hip_ray = _direction(0.5 * (_direction(d[:, hips[0]]) + _direction(d[:, hips[1]])))
        torso0 = _consistent_length(
            TORSO_LENGTH_M, _projected_length(shoulder_mid, hip_ray, hip_seen)
        )
        view = _direction(shoulder_mid)

        def lean_prior(children: FloatArray, rows: np.ndarray) -> FloatArray:
            spine = _direction(children - shoulder_mid[rows, None])  # shoulders -> hips
            # Lean: the spine's angle out of the plane facing the camera, positive with
            # the hips farther away (the torso leaning toward the camera).
            lean = np.arcsin(np.clip(np.sum(spine * view[rows, None], axis=-1), -1.0, 1.0))
            return ((lean - np.radians(LEAN_DEG)) / np.radians(LEAN_SIGMA_DEG)) ** 2

        # The torso's length, like the arms', is one per sequence: the scale (on its
        # bone-length-consistent length) that makes the sequence most probable.
        rows = _sample(np.flatnonzero(hip_seen), SEARCH_FRAMES)
        best_torso: tuple[float, float] | None = None
        for scale in TORSO_SCALES:
            length = scale * torso0
            sigma_t = np.hypot(LENGTH_SIGMA * length, noise_m[rows])
            _, mid_cost = segment_candidates(
                shoulder_mid[rows], hip_ray[rows], length, sigma_t,
                functools.partial(lean_prior, rows=rows),
            )  # fmt: skip
            total = float(np.nan_to_num(mid_cost.min(axis=1), posinf=1e6).mean())
            total += (np.log(length / TORSO_LENGTH_M) / PROPORTION_SIGMA) ** 2
            if best_torso is None or total < best_torso[0] - 1e-9:
                best_torso = (total, length)
        assert best_torso is not None
        torso_len = best_torso[1]
        sigma_t = np.hypot(LENGTH_SIGMA * torso_len, noise_m)
        mids, mid_cost = segment_candidates(
            shoulder_mid, hip_ray, torso_len, sigma_t, functools.partial(lean_prior, rows=pick)
        )
        mid_cost = np.where(hip_seen[:, None] & np.isfinite(mid_cost), mid_cost, 0.0)
        pts = np.where(hip_seen[:, None, None], mids, np.nan)[:, :, None][None]
        hip_mid = mids[pick, viterbi(mid_cost[None], pts, sigma_move)[0]]
        # Each hip on its ray, turned with the shoulders (their depth offsets scaled by
        # the hip line's image length over the shoulder line's).
        ratio = np.linalg.norm(smooth[:, hips[0]] - smooth[:, hips[1]], axis=-1) / np.maximum(
            np.linalg.norm(smooth[:, ls] - smooth[:, rs], axis=-1), _EPS
        )
        offset = 0.5 * (out[:, ls, 2] - out[:, rs, 2]) * ratio
        for h, sign in zip(hips, (1.0, -1.0), strict=True):
            out[hip_seen, h] = (d[:, h] * (hip_mid[:, 2] + sign * offset)[:, None])[hip_seen]
        spine_up = shoulder_mid - hip_mid
        Ys[hip_seen] = spine_up[hip_seen]
        lean_deg = np.degrees(np.arcsin(np.clip(np.sum(_direction(-spine_up) * view, -1), -1, 1)))
    Ys = _direction(Ys - np.sum(Ys * Xs, axis=-1, keepdims=True) * Xs)
    Zs: FloatArray = np.asarray(np.cross(Xs, Ys), dtype=np.float64)
    neck = _KP["neck"]
    neck_ok = torso & seen[:, neck]
    out[neck_ok, neck] = (d[:, neck] * shoulder_mid[:, 2:3])[neck_ok]
    nose_ok = torso & seen[:, nose]
    nose_depth = shoulder_mid[:, 2] + NOSE_TORSO_M[2] * Zs[:, 2] + NOSE_TORSO_M[1] * Ys[:, 2]
    out[nose_ok, nose] = (d[:, nose] * nose_depth[:, None])[nose_ok]
    out[~torso] = np.nan

    # Proportions, one set per sequence: the person's size relative to the prior shoulder
    # width (all depths scale with it: a similar scene about the camera centre) and the
    # arms' relative to it, chosen by how probable they make the sequence (its frames'
    # priors, the hands' apparent sizes, the proportion priors), on up to SEARCH_FRAMES
    # frames. Then per frame the elbow's two candidates and each wrist's two given its
    # elbow (4 states per arm), chosen jointly over time.
    sh1 = np.stack([out[:, ls], out[:, rs]], axis=1)  # (T, 2, 3) at scale 1
    el_ray = np.stack([d[:, _KP["left_elbow"]], d[:, _KP["right_elbow"]]], axis=1)
    wr_ray = np.stack([d[:, _KP["left_wrist"]], d[:, _KP["right_wrist"]]], axis=1)
    el_ok = torso[:, None] & np.isfinite(el_ray).all(axis=-1)
    wr_ok = el_ok & np.isfinite(wr_ray).all(axis=-1)
    priors = (float(shape.upper_arm.mean()), float(shape.forearm.mean()))
    upper_seen = _projected_length(sh1, el_ray, el_ok)
    exact_elbows, _ = ray_sphere(
        sh1, el_ray, np.full((T, 2), _consistent_length(priors[0], upper_seen))
    )
    # The true elbow is one of its roots: the forearm is at least as long as the nearer
    # of the two roots' distances to the wrist ray.
    fore_seen = _projected_length(exact_elbows, np.repeat(wr_ray[:, :, None], 2, 2), wr_ok)
    hand_z = np.full((T, 2), np.nan) if hand_depth_m is None else np.asarray(hand_depth_m, float)
    rows = _sample(np.flatnonzero(el_ok.any(axis=1)), SEARCH_FRAMES)
    seen_lengths = (upper_seen, fore_seen)

    def arm_lengths(body_scale: float, scales: tuple[float, float]) -> tuple[float, float]:
        """Upper arm and forearm [m] of a person ``body_scale`` times the prior shoulder
        width with arms ``scales`` times the prior, never shorter than their projections
        (which grow with the person's size: the whole scene scales about the camera)."""
        upper, fore = (
            float(min(max(body_scale * seen, scale * prior), LENGTH_MAX_RATIO * prior))
            if np.isfinite(seen)
            else scale * prior
            for seen, scale, prior in zip(seen_lengths, scales, priors, strict=True)
        )
        return upper, fore

    def sequence_cost(body_scale: float, scales: tuple[float, float]) -> float:
        upper, fore = arm_lengths(body_scale, scales)
        frame = _TorsoAxes(
            body_scale * shoulder_mid[rows], Xs[rows], Ys[rows], Zs[rows],
            body_scale * width, body_scale * torso_len,
        )  # fmt: skip
        cand = _arm_candidates(
            body_scale * sh1[rows], el_ray[rows], wr_ray[rows], el_ok[rows], wr_ok[rows],
            upper, fore, frame, body_scale * noise_m[rows], hand_z[rows],
        )  # fmt: skip
        total = float(cand.cost.min(axis=-1).sum()) / max(int(el_ok[rows].sum()), 1)
        ratios = (body_scale, body_scale * torso_len / TORSO_LENGTH_M, upper / priors[0],
                  fore / priors[1])  # fmt: skip
        return total + sum((np.log(r) / PROPORTION_SIGMA) ** 2 for r in ratios)

    # Coordinate search: the person's size, then each arm segment, then the size again.
    body_scale, scales = 1.0, (1.0, 1.0)
    for step in ("size", "upper", "fore", "size"):
        if step == "size":
            body_scale = min(BODY_SCALES, key=lambda c: sequence_cost(c, scales))
        elif step == "upper":
            scales = min(((a, scales[1]) for a in SEGMENT_SCALES),
                         key=lambda sc: sequence_cost(body_scale, sc))  # fmt: skip
        else:
            scales = min(((scales[0], a) for a in SEGMENT_SCALES),
                         key=lambda sc: sequence_cost(body_scale, sc))  # fmt: skip
    out *= body_scale  # the whole lifted torso: a similar scene about the camera centre
    depth *= body_scale
    width *= body_scale
    torso_len *= body_scale
    noise_m = noise_m * body_scale
    upper, fore = arm_lengths(body_scale, scales)
    lengths = {"shoulder_width": width, "torso": torso_len, "upper_arm": upper, "forearm": fore}
    sh = body_scale * sh1
    frame = _TorsoAxes(body_scale * shoulder_mid, Xs, Ys, Zs, width, torso_len)
    cand = _arm_candidates(sh, el_ray, wr_ray, el_ok, wr_ok, upper, fore, frame, noise_m, hand_z)
    cost_b, pts_b = cand.cost.transpose(1, 0, 2), cand.points.transpose(1, 0, 2, 3, 4)
    states = viterbi(cost_b, pts_b, sigma_move).T  # (T, 2)
    el = np.take_along_axis(cand.elbows, states[..., None, None], axis=2)[:, :, 0]
    wr = np.take_along_axis(cand.wrists, states[..., None, None], axis=2)[:, :, 0]
    el[~el_ok] = np.nan
    wr[~wr_ok] = np.nan
    for s, side in enumerate(_SIDE_NAMES):
        arm = np.concatenate([el[:, s] - sh[:, s], wr[:, s] - sh[:, s]], axis=1)  # (T, 6)
        arm[~torso] = np.nan
        filled, spans = bridge_gaps(arm[torso])
        if spans is None:
            # Never seen: the arm hangs relaxed in the torso frame.
            R = np.stack([Xs, Ys, Zs], axis=-1)[torso]  # torso axes in camera coordinates
            relaxed = np.einsum("tij,kj->tki", R, _relaxed_arm_torso(upper, fore))
            filled = relaxed.reshape(-1, 6)
            notes.append(f"lift2d: {side} arm never seen: lifted hanging relaxed")
        elif spans:
            n = sum(b - a + 1 for a, b in spans)
            notes.append(f"lift2d: {side} arm bridged over {n} frame(s) without its keypoints")
        full = np.full((T, 6), np.nan)
        full[torso] = filled
        out[:, _KP[f"{side}_elbow"]] = full[:, :3] + sh[:, s]
        out[:, _KP[f"{side}_wrist"]] = full[:, 3:] + sh[:, s]
    lean_note = (
        f", leaning {np.nanmedian(lean_deg[hip_seen]):.0f}° toward the camera"
        if hip_seen.any()
        else ", hips unseen (no lean)"
    )
    notes.append(
        f"lift2d: body lifted from 2D in {int(torso.sum())} frames (median depth "
        f"{np.nanmedian(depth):.2f} m, torso turned {np.nanmedian(turn_deg[torso]):.0f}° "
        f"from facing the camera{lean_note}; shoulders {width:.3f} m, torso {torso_len:.3f} m, "
        f"upper arm {upper:.3f} m, forearm {fore:.3f} m)"
    )
    return LiftedBody(out, depth, lengths, tuple(notes))


class _TorsoAxes(NamedTuple):
    """The lifted torso per frame: shoulder midpoint (T, 3) [m], axes X left, Y up,
    Z forward (T, 3) in camera coordinates, shoulder width and torso length [m]."""

    origin: FloatArray
    X: FloatArray
    Y: FloatArray
    Z: FloatArray
    width: float
    length: float


class _ArmCandidates(NamedTuple):
    """Both arms' 4 states per frame (2 elbow × 2 wrist candidates, state = 2·elbow +
    wrist): elbows, wrists (T, 2, 4, 3) [m], their prior costs (T, 2, 4) (0 where the arm
    is unseen) and the points continuity compares (T, 2, 4, 2, 3), shoulder-relative."""

    elbows: FloatArray
    wrists: FloatArray
    cost: FloatArray
    points: FloatArray


def _arm_candidates(
    sh: FloatArray,
    el_ray: FloatArray,
    wr_ray: FloatArray,
    el_ok: BoolArray,
    wr_ok: BoolArray,
    upper: float,
    fore: float,
    torso: _TorsoAxes,
    noise_m: FloatArray,
    hand_depth_m: FloatArray,
) -> _ArmCandidates:
    """Elbow and wrist candidates of both arms (``sh`` (T, 2, 3) shoulders [m], rays
    (T, 2, 3), seen masks (T, 2), ``noise_m`` (T,) a keypoint's noise at the body's depth
    [m], ``hand_depth_m`` (T, 2) the depth of the wrist the hand's size implies, NaN where
    unknown) under the arm priors."""
    T = sh.shape[0]
    fwd = torso.Z[:, None, None, :]  # (T, 1, 1, 3) against (T, 2, G, 3)

    def elbow_prior(children: FloatArray) -> FloatArray:
        forward = np.sum((children - sh[:, :, None]) * fwd, axis=-1) / upper
        return _hinge(-forward / BEHIND_SIGMA) + ((forward - UPPER_FORWARD) / FORWARD_SIGMA) ** 2

    sigma_seg = np.hypot(LENGTH_SIGMA, noise_m[:, None] / np.array([upper, fore]))  # (T, 2)
    elbows, el_cost = segment_candidates(sh, el_ray, upper, sigma_seg[:, :1] * upper, elbow_prior)
    fwd4 = torso.Z[:, None, None, None, :]
    left4 = torso.X[:, None, None, None, :]
    up4_axis = torso.Y[:, None, None, None, :]
    origin = torso.origin[:, None, None, None]
    sh4 = sh[:, :, None, None]
    el4 = elbows[:, :, :, None]
    up4 = _direction(elbows - sh[:, :, None])[:, :, :, None]
    hand_z = hand_depth_m[:, :, None, None]

    def wrist_prior(children: FloatArray) -> FloatArray:
        fa = children - el4  # (T, 2, 2, G, 3)
        forward = np.sum(fa * fwd4, axis=-1) / fore
        cost = ((forward - FOREARM_FORWARD) / FORWARD_SIGMA) ** 2
        reach = np.sum((children - sh4) * fwd4, axis=-1) / (upper + fore)
        cost += _hinge(-reach / BEHIND_SIGMA)
        fn = _direction(fa)
        cos = np.sum(fn * up4, axis=-1)
        bent = fn - cos[..., None] * up4  # the forearm's part across the upper arm
        cost += _hinge(-np.sum(bent * fwd4, axis=-1) / BEHIND_SIGMA)
        flexion = np.arccos(np.clip(cos, -1.0, 1.0))
        cost += _hinge((flexion - ELBOW_MAX_FLEXION_RAD) / FLEXION_SIGMA_RAD)
        # The hand's apparent size: an average hand that large lies at hand_z.
        size = ((children[..., 2] - hand_z) / (HAND_DEPTH_SIGMA * hand_z)) ** 2
        cost += np.where(np.isfinite(size), size, 0.0)
        # Hands stay outside the body: in front of the chest and the face.
        rel = children - origin
        local = np.stack(
            [np.sum(rel * left4, -1), np.sum(rel * up4_axis, -1), np.sum(rel * fwd4, -1)], -1
        )
        return cost + _inside_body_cost(local, torso.width, torso.length)

    wrists, wr_cost = segment_candidates(
        elbows,
        np.repeat(wr_ray[:, :, None], 2, axis=2),
        fore,
        np.repeat(sigma_seg[:, 1:] * fore, 2, axis=1)[:, :, None],
        wrist_prior,
    )  # (T, 2, 2 elbow, 2 wrist, 3)
    elbows_s = np.repeat(elbows, 2, axis=2)
    wrists_s = wrists.reshape(T, 2, 4, 3)
    cost = np.repeat(el_cost, 2, axis=2) + np.where(wr_ok[..., None], wr_cost.reshape(T, 2, 4), 0.0)
    cost = np.where(el_ok[..., None] & np.isfinite(cost), cost, 0.0)
    # Wrist candidates only count where the wrist is seen; otherwise the elbow alone.
    pts = np.stack(
        [
            elbows_s - sh[:, :, None],
            np.where(wr_ok[..., None, None], wrists_s, np.nan) - sh[:, :, None],
        ],
        axis=3,
    )  # (T, 2, 4, 2, 3)
    pts = np.where(el_ok[..., None, None, None], pts, np.nan)
    return _ArmCandidates(elbows_s, wrists_s, cost, pts)


def _sample(frames: np.ndarray, n: int) -> np.ndarray:
    """At most ``n`` of ``frames`` (sorted indices), evenly spread."""
    if frames.size <= n:
        return frames
    return frames[np.round(np.linspace(0, frames.size - 1, n)).astype(int)]


def _inside_body_cost(local: FloatArray, width: float, torso_length: float) -> FloatArray:
    """(...) cost of wrist points (..., 3) [m] in torso axes (shoulder-midpoint origin, X
    left, Y up, Z forward) lying inside the chest or the head: in front of the body's
    surface costs nothing, each BODY_SURFACE_SIGMA_M behind it one unit."""
    x, y, zf = local[..., 0], local[..., 1], local[..., 2]
    chest = (np.abs(x) < CHEST_HALF_WIDTH * width) & (y < 0.0) & (y > -torso_length)
    head = (np.abs(x) < HEAD_HALF_WIDTH_M) & (y >= 0.0) & (y < HEAD_HEIGHT_M)
    inside = (chest | head) & (zf > -BODY_BACK_M)
    return np.where(inside, _hinge((BODY_FRONT_M - zf) / BODY_SURFACE_SIGMA_M), 0.0)


def _relaxed_arm_torso(upper: float, fore: float) -> FloatArray:
    """(2, 3) elbow and wrist of a relaxed arm relative to its shoulder, torso axes (X left,
    Y up, Z forward) [m]: hanging, the elbow flexed 10° forward."""
    flex = np.radians(10.0)
    elbow = np.array([0.0, -upper, 0.0])
    wrist = elbow + fore * np.array([0.0, -np.cos(flex), np.sin(flex)])
    return np.stack([elbow, wrist])


# ------------------------------------------------------------------------------- hands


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


class _HandModel:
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
        self.thumb_rest = _direction(THUMB1_REST_DIRECTION * mirror)
        self.thumb_flex = _direction(THUMB1_FLEXION_DIRECTION * mirror)


def _palm_candidates(offsets_m: FloatArray, template: FloatArray) -> FloatArray:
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
    Bm = A / np.maximum(sigma1, _EPS)[:, None, None]
    gap = np.eye(2) - np.einsum("nki,nkj->nij", Bm, Bm)  # ζ ζᵀ, rank one
    w, v = np.linalg.eigh(gap)
    zeta = np.sqrt(np.maximum(w[:, 1], 0.0))[:, None] * v[:, :, 1]  # (N, 2)
    out = np.empty((A.shape[0], 2, 3, 3))
    for c, sign in enumerate((1.0, -1.0)):
        c1 = np.concatenate([Bm[:, :, 0], sign * zeta[:, :1]], axis=1)
        c2 = np.concatenate([Bm[:, :, 1], sign * zeta[:, 1:]], axis=1)
        c1 = _direction(c1)
        c2 = _direction(c2 - np.sum(c2 * c1, axis=-1, keepdims=True) * c1)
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


def _refine_palm(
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
    """Lift (T, 2, 21, 2) hand keypoints [px] to camera 3D [m] (module docstring).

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
            _HandModel(shape, side),
        )
        points[frames, side] = hand
        scale[side] = s
        notes.append(
            f"lift2d: {_SIDE_NAMES[side]} hand lifted from 2D in {frames.size} frames (size "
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
    model: _HandModel,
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
    own_depth = f / np.maximum(_apparent_scale(offsets, model.palm), _EPS)
    wrist = ray[:, 0] * np.where(np.isfinite(body_depth), body_depth, own_depth)[:, None]
    starts = _palm_candidates(offsets / f, model.palm)  # (N, 2, 3, 3)
    Rs = np.empty((N, 2, 3, 3))
    ks, rms = np.empty((N, 2)), np.empty((N, 2))
    for c in range(2):
        Rs[:, c], ks[:, c], rms[:, c] = _refine_palm(starts[:, c], wrist, model.palm, palm_px, K)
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
    thumb_flex = _direction(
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
            scale = _apparent_scale(palm - palm[:, :1], _HandModel(shape, side).palm)
            out[rows, side] = f / np.maximum(scale, _EPS)
    return out


def _apparent_scale(offsets_px: FloatArray, template: FloatArray) -> FloatArray:
    """(N,) the palm's in-plane scale [px/m]: the larger singular value of the affine map
    from the template's plane to the image (a plane always keeps one direction unshortened)."""
    centred = template - template.mean(axis=0)
    _, _, Vt = np.linalg.svd(centred)
    ab = template @ Vt[:2].T
    design = np.concatenate([ab, np.ones((ab.shape[0], 1))], axis=1)
    coef, *_ = np.linalg.lstsq(design, offsets_px.transpose(1, 0, 2).reshape(6, -1), rcond=None)
    A = coef[:2].reshape(2, -1, 2).transpose(1, 2, 0)
    return np.linalg.svd(A, compute_uv=False)[:, 0]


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
            v = _direction(child - parent)
            flex = np.arctan2(np.sum(v * flex_dir, axis=-1), np.sum(v * prev, axis=-1))
            side = np.sum(v * np.cross(prev, flex_dir), axis=-1)
            cost[:, state] += _hinge((lo - flex) / FLEXION_SIGMA_RAD)
            cost[:, state] += _hinge((flex - hi) / FLEXION_SIGMA_RAD)
            cost[:, state] += (np.arcsin(np.clip(side, -1.0, 1.0)) / lateral_sigma[seg]) ** 2
            pts[:, state, seg] = child
            # The next segment flexes about the same axis: its rest is this segment, its
            # flexion direction this one's turned by the flexion.
            axis = np.cross(prev, flex_dir)
            flex_dir = _direction(np.cross(axis, v))
            parent, prev = child, v
    return np.nan_to_num(cost, nan=0.0), pts
