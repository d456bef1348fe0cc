"""Lifting the body: the root depth from the shoulder width, the shoulders' yaw, the hips'
lean, the per-sequence proportions, and each arm's candidates chosen over time."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from retarget_framework.errors import InputError
from retarget_framework.geometry import project
from retarget_framework.temporal import bridge_gaps, gaussian_smooth_valid
from retarget_framework.types import BODY_KEYPOINTS, N_BODY, SIDES, FloatArray
from retarget_plugins.human.rig.shape import RigShape
from retarget_plugins.observers.lift2d.arms import (
    TorsoAxes,
    arm_candidates,
    relaxed_arm_torso,
)
from retarget_plugins.observers.lift2d.geometry import (
    EPS,
    MIN_KEYPOINT_CONF,
    SEGMENT_GRID,
    direction,
    ray_sphere,
    rays,
    segment_candidates,
)
from retarget_plugins.observers.lift2d.lengths import (
    LENGTH_MAX_RATIO,
    LENGTH_SIGMA,
    consistent_length,
    projected_length,
)
from retarget_plugins.observers.lift2d.viterbi import viterbi

__all__ = ["LiftedBody", "lift_body"]

BODY_SMOOTHING_S = 0.067  # σ of the temporal smoothing of the body keypoints [s]
KEYPOINT_SIGMA_PX = 2.0  # a keypoint's noise [px], added to a segment's length uncertainty
# Root depth: low quantile of the per-frame facing bound over a window, then smoothed.
DEPTH_WINDOW_S = 1.0  # half-width of the window [s]
DEPTH_QUANTILE = 0.1
DEPTH_SMOOTHING_S = 0.25  # σ of the Gaussian smoothing of the root depth [s]
# Nose relative to the shoulder midpoint in torso axes (X left, Y up, Z forward) [m].
NOSE_TORSO_M = np.array([0.0, 0.22, 0.10])
NOSE_SIGMA_M = 0.04  # spread of the nose about that place (head turns) [m]
# Continuity: a point may move this fast before a root switch costs one unit [m/s].
MOVE_SIGMA_M_S = 3.0
YAW_SIGMA = 0.5  # sin of the torso's yaw from facing the camera (30° costs one unit)
# Torso: the hip line lies this far below the shoulder line [m] (an adult of the rig's
# shoulder width). Its projection cannot tell a lean below ~20° (acos of a length ratio
# known to a few %): the lean takes the prior there. Cameras film signers from about head
# height, so the torso leans toward the camera: MediaPipe's metric world landmarks of the
# three real signing clips in ../shared/data lean 15°, 19° and 20° (medians).
TORSO_LENGTH_M = 0.50
LEAN_DEG = 15.0
LEAN_SIGMA_DEG = 10.0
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
_KP = {name: i for i, name in enumerate(BODY_KEYPOINTS)}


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
    (:func:`.hands.hand_size_depth`), NaN where unseen. The method: the package docstring.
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
        facing = width * np.sqrt(aa) / np.sqrt(np.maximum(aa * bb - ab**2, EPS))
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
        X = direction(left - right)
        camera_up = np.array([0.0, -1.0, 0.0])
        Y = direction(camera_up - np.sum(camera_up * X, axis=-1, keepdims=True) * X)
        Zf = np.cross(X, Y)
        nose_pred = mid + NOSE_TORSO_M[1] * Y + NOSE_TORSO_M[2] * Zf  # (T, 2, 3)
        line = direction(body_2d[:, ls] - body_2d[:, rs])
        offset = np.sum((project(nose_pred, K) - body_2d[:, None, nose]) * line[:, None], -1)
        sigma_px = NOSE_SIGMA_M * f / z
        nose_cost = np.where(seen[:, nose, None], (offset / sigma_px[:, None]) ** 2, 0.0)
    nose_cost = np.where(torso[:, None], np.nan_to_num(nose_cost), 0.0)
    sh_pts = np.where(torso[:, None, None, None], np.stack([left, right], axis=2), np.nan)
    yaw = viterbi(nose_cost[None], sh_pts[None], sigma_move)[0]
    pick = np.arange(T)
    out[:, ls], out[:, rs] = left[pick, yaw], right[pick, yaw]
    shoulder_mid = mid[pick, yaw]
    Xs = direction(out[:, ls] - out[:, rs])
    turn_deg = np.degrees(np.arcsin(np.clip(2 * np.abs(deltas[pick, yaw]) / width, 0, 1)))

    # Hips: the hip midpoint on its ray at the torso's length below the shoulder
    # midpoint, leaning by the prior where its projection cannot tell.
    hips = (_KP["left_hip"], _KP["right_hip"])
    hip_seen = torso & seen[:, hips[0]] & seen[:, hips[1]]
    Ys = np.broadcast_to(np.array([0.0, -1.0, 0.0]), (T, 3)).copy()
    lean_deg = np.full(T, np.nan)
    torso_len = TORSO_LENGTH_M
    if hip_seen.any():
        hip_ray = direction(0.5 * (direction(d[:, hips[0]]) + direction(d[:, hips[1]])))
        torso0 = consistent_length(
            TORSO_LENGTH_M, projected_length(shoulder_mid, hip_ray, hip_seen)
        )
        view = direction(shoulder_mid)

        def lean_prior(children: FloatArray, rows: np.ndarray) -> FloatArray:
            spine = direction(children - shoulder_mid[rows, None])  # shoulders -> hips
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
            np.linalg.norm(smooth[:, ls] - smooth[:, rs], axis=-1), EPS
        )
        offset = 0.5 * (out[:, ls, 2] - out[:, rs, 2]) * ratio
        for h, sign in zip(hips, (1.0, -1.0), strict=True):
            out[hip_seen, h] = (d[:, h] * (hip_mid[:, 2] + sign * offset)[:, None])[hip_seen]
        spine_up = shoulder_mid - hip_mid
        Ys[hip_seen] = spine_up[hip_seen]
        lean_deg = np.degrees(np.arcsin(np.clip(np.sum(direction(-spine_up) * view, -1), -1, 1)))
    Ys = direction(Ys - np.sum(Ys * Xs, axis=-1, keepdims=True) * Xs)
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
    upper_seen = projected_length(sh1, el_ray, el_ok)
    exact_elbows, _ = ray_sphere(
        sh1, el_ray, np.full((T, 2), consistent_length(priors[0], upper_seen))
    )
    # The true elbow is one of its roots: the forearm is at least as long as the nearer
    # of the two roots' distances to the wrist ray.
    fore_seen = projected_length(exact_elbows, np.repeat(wr_ray[:, :, None], 2, 2), wr_ok)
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
        frame = TorsoAxes(
            body_scale * shoulder_mid[rows], Xs[rows], Ys[rows], Zs[rows],
            body_scale * width, body_scale * torso_len,
        )  # fmt: skip
        cand = arm_candidates(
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
    frame = TorsoAxes(body_scale * shoulder_mid, Xs, Ys, Zs, width, torso_len)
    cand = arm_candidates(sh, el_ray, wr_ray, el_ok, wr_ok, upper, fore, frame, noise_m, hand_z)
    cost_b, pts_b = cand.cost.transpose(1, 0, 2), cand.points.transpose(1, 0, 2, 3, 4)
    states = viterbi(cost_b, pts_b, sigma_move).T  # (T, 2)
    el = np.take_along_axis(cand.elbows, states[..., None, None], axis=2)[:, :, 0]
    wr = np.take_along_axis(cand.wrists, states[..., None, None], axis=2)[:, :, 0]
    el[~el_ok] = np.nan
    wr[~wr_ok] = np.nan
    for s, side in enumerate(SIDES):
        arm = np.concatenate([el[:, s] - sh[:, s], wr[:, s] - sh[:, s]], axis=1)  # (T, 6)
        arm[~torso] = np.nan
        filled, spans = bridge_gaps(arm[torso])
        if spans is None:
            # Never seen: the arm hangs relaxed in the torso frame.
            R = np.stack([Xs, Ys, Zs], axis=-1)[torso]  # torso axes in camera coordinates
            relaxed = np.einsum("tij,kj->tki", R, relaxed_arm_torso(upper, fore))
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


def _sample(frames: np.ndarray, n: int) -> np.ndarray:
    """At most ``n`` of ``frames`` (sorted indices), evenly spread."""
    if frames.size <= n:
        return frames
    return frames[np.round(np.linspace(0, frames.size - 1, n)).astype(int)]
