"""Frame-wise landmarks for a hand close-up (hands, but no body in any frame): relaxed arms,
the arm of a seen hand holding it where the image shows it, so that the rig's fit holds
the arms and fits the hands -- numpy only.
"""

from __future__ import annotations

import numpy as np

from retarget_framework.errors import InputError
from retarget_framework.geometry import unit
from retarget_framework.temporal import gaussian_smooth_valid
from retarget_framework.types import (
    BODY_KEYPOINTS,
    HAND_MIDDLE,
    HAND_WRIST,
    N_HAND_LANDMARKS,
    FloatArray,
    Observations,
)
from retarget_plugins.human.rig.shape import nearest_true
from retarget_plugins.reconstruction.framewise import RELAXED_ARM_BODY

_KP = {name: i for i, name in enumerate(BODY_KEYPOINTS)}

# Hand-only input: the arm holding a seen hand reaches toward the camera, its upper arm
# along this direction (camera axes: forward toward the camera and a little down) made
# perpendicular to the forearm.
HAND_ONLY_UPPER_ARM_CAMERA: FloatArray = np.array([0.0, 0.3, -1.0]) / np.hypot(0.3, 1.0)
HAND_ONLY_SMOOTHING_FRAMES = 2.0  # σ of the smoothing of a hand's distal axis [frames]


def hand_only_landmarks(obs: Observations) -> tuple[FloatArray, FloatArray]:
    """Frame-wise body (T, K, 3) and hands (T, 2, 21, 3) [m, camera] for observations with
    hands but no body in any frame (a hand close-up).

    The body is the ``framewise`` reconstruction's relaxed one
    (:data:`~retarget_plugins.reconstruction.framewise.RELAXED_ARM_BODY`, its segment lengths
    too), placed, as there, at the hands' median depth. An arm whose hand is never seen
    hangs relaxed. An arm whose hand is seen holds it where the image shows it: the wrist
    on its 2D wrist's ray, the forearm continuing the hand's distal axis (wrist → middle
    knuckle, smoothed over time), the upper arm reaching toward the camera
    (:data:`HAND_ONLY_UPPER_ARM_CAMERA`, perpendicular to the forearm); the torso follows
    that shoulder (the mean over both arms when both hands are seen). A relaxed hanging
    forearm cannot hold a hand pointing up (the rig's wrist extends by 63° at most): a fit
    of such a hand on it bends every finger to make up the orientation. The depth is one
    per sequence (the median), as one hand's image size gives it poorly frame by frame (a
    false detection reads metres away) and per frame it would shake the arm. A hand's
    depth is its frame-wise 3D wrist's where finite, else the one its size implies: the
    weak-perspective ratio of its pixel offsets from the wrist to its wrist-local 3D
    offsets (camera axes, so a foreshortened hand is measured as such); without 2D hands
    the frame-wise 3D wrist places it. Frames without a hand hold the nearest frame's arm.

    Raises:
        InputError: no hand either, in any frame.
    """
    T = obs.frames
    local = np.full((T, 2, N_HAND_LANDMARKS, 3), np.nan)
    wrist = np.full((T, 2, 3), np.nan)
    if obs.init_hand_3d is not None:
        local = obs.init_hand_3d - obs.init_hand_3d[:, :, :1]
        wrist = obs.init_hand_3d[:, :, 0].copy()
    depth = wrist[..., 2].copy()
    ray = None
    if obs.hand_local_3d is not None:
        conf = np.ones((T, 2)) if obs.hand_local_conf is None else obs.hand_local_conf
        tracked = (conf > 0) & np.all(np.isfinite(obs.hand_local_3d), axis=(2, 3))
        local = np.where(tracked[..., None, None], obs.hand_local_3d, local)
    if obs.hand_2d is not None:
        K = obs.intrinsics
        px = obs.hand_2d
        # Weak perspective: the hand's pixel offsets from its wrist are its wrist-local
        # (camera-axes) offsets times f / depth; their least-squares ratio is the depth
        # (the local 3D's orientation says how foreshortened the hand is).
        offsets_px = (px - px[:, :, :1]) / np.diag(K)[:2]  # (T, 2, 21, 2) at unit depth
        local_xy = local[..., :2]
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.sum(offsets_px * local_xy, axis=(-1, -2)) / np.sum(
                local_xy**2, axis=(-1, -2)
            )
            own = 1.0 / ratio
        depth = np.where(np.isfinite(depth), depth, own)
        ray = np.concatenate([(px[:, :, 0] - K[:2, 2]) / np.diag(K)[:2], np.ones((T, 2, 1))], -1)
    seen = obs.valid[:, None] & np.all(np.isfinite(local), axis=(2, 3))
    seen &= np.isfinite(depth) & (depth > 0)
    seen &= np.all(np.isfinite(wrist if ray is None else ray), axis=-1)
    if not seen.any():
        raise InputError(
            f"sequence {obs.sequence!r}: no frame has shoulders, elbows and wrists in 3D, and "
            f"no hand was seen either (sources {list(obs.sources)}): nothing to retarget"
        )
    if ray is not None:
        wrist = ray * float(np.median(depth[seen]))
    relaxed = np.asarray(RELAXED_ARM_BODY, dtype=np.float64)  # (6, 3) sh L/R, el L/R, wr L/R
    upper = np.linalg.norm(relaxed[2:4] - relaxed[0:2], axis=-1)  # (2,) [m]
    fore = np.linalg.norm(relaxed[4:6] - relaxed[2:4], axis=-1)
    arms = np.broadcast_to(relaxed, (T, 6, 3)).copy()  # relative to the shoulder midpoint
    shifts = np.zeros((T, 2, 3))
    for s in range(2):
        if not seen[:, s].any():
            continue
        rows = nearest_true(seen[:, s])
        distal = np.nan_to_num(
            unit(local[:, s, HAND_MIDDLE[0]] - local[:, s, HAND_WRIST], undefined=np.nan)
        )
        smooth = gaussian_smooth_valid(distal, HAND_ONLY_SMOOTHING_FRAMES, seen[:, s])
        distal = unit(smooth, undefined=np.nan)[rows]
        g = HAND_ONLY_UPPER_ARM_CAMERA
        u = unit(g - np.sum(distal * g, axis=-1, keepdims=True) * distal, undefined=np.nan)
        w = wrist[rows, s]
        elbow = w - fore[s] * distal
        shoulder = elbow - upper[s] * u
        shifts[:, s] = shoulder - relaxed[s]
        arms[:, 2 + s] = elbow - shoulder + relaxed[s]
        arms[:, 4 + s] = w - shoulder + relaxed[s]
    arms_seen = seen.any(axis=0)
    shift = shifts[:, arms_seen].mean(axis=1)  # (T, 3)
    body = np.full((T, len(BODY_KEYPOINTS), 3), np.nan)
    for k, name in enumerate(("shoulder", "elbow", "wrist")):
        for side_i, side in enumerate(("left", "right")):
            body[:, _KP[f"{side}_{name}"]] = arms[:, 2 * k + side_i] + shift
    body[:, _KP["neck"]] = 0.5 * (body[:, _KP["left_shoulder"]] + body[:, _KP["right_shoulder"]])
    wrists = body[:, [_KP["left_wrist"], _KP["right_wrist"]]]
    hands = np.where(seen[..., None, None], local + wrists[:, :, None], np.nan)
    return body, hands
