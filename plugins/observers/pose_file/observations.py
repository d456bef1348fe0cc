"""A read ``.pose`` file to :class:`~retarget_framework.types.Observations`: hand sides
by geometry, the body placed in the camera or lifted from 2D, wrist-local hands, notes on
the image, and a rotated recording turned upright."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from retarget_framework.types import (
    BODY_KEYPOINTS,
    HAND_WRIST,
    N_HAND_LANDMARKS,
    N_HANDS,
    SIDES,
    FloatArray,
    Observations,
)
from retarget_plugins.observers.lift2d.body import lift_body
from retarget_plugins.observers.lift2d.geometry import MIN_KEYPOINT_CONF, back_project
from retarget_plugins.observers.lift2d.hands import hand_size_depth, lift_hands
from retarget_plugins.observers.mediapipe_layout import body_index_map, map_body
from retarget_plugins.observers.pose_file.reader import PoseFile
from retarget_plugins.observers.upright import (
    ROTATED_AXIS_DEG,
    ROTATED_FRAME_FRACTION,
    body_up_px,
    turn_camera_xy,
    turn_px,
    turned_size,
    upright_quarter_turns,
)
from retarget_plugins.observers.video.geometry import (
    HAND_GATE_FOREARMS,
    MIN_GATE_PX,
    MIN_PLACE_VISIBILITY,
    assign_hands,
    place_in_camera,
)

__all__ = ["image_notes", "observations_from_pose_file", "perspective_hands", "turned_upright"]

OUTSIDE_IMAGE_NOTE_FRACTION = 0.2  # note keypoints outside the image above this fraction
# The keypoints of a whole clip spanning less than this fraction of the declared image in
# both directions suggest a wrong header (the default camera comes from it).
SMALL_EXTENT_FRACTION = 0.3
_WRIST = (BODY_KEYPOINTS.index("left_wrist"), BODY_KEYPOINTS.index("right_wrist"))
_ELBOW = (BODY_KEYPOINTS.index("left_elbow"), BODY_KEYPOINTS.index("right_elbow"))


def observations_from_pose_file(pf: PoseFile, K: FloatArray, sequence: str) -> Observations:
    """Camera geometry, hand sides and 3D from one read file."""
    T = pf.body_px.shape[0]
    notes = [f"pose_file: {pf.path.name}, {pf.layout} layout, {T} frames at {pf.fps:.2f} fps"]
    if pf.quarter_turns:
        notes.append(
            f"pose_file: a rotated recording (the body's vertical {90 * pf.quarter_turns}° "
            "clockwise from the image's up in most frames): the keypoints were turned "
            "upright before reconstruction (observer.upright=false keeps them as recorded)"
        )
    index = body_index_map(pf.body_names)
    missing = [k for k, i in zip(BODY_KEYPOINTS, index, strict=True) if i is None]
    if missing and missing != ["neck"]:
        notes.append(f"pose_file: the layout lacks body keypoints {missing} (confidence 0)")
    body_2d, body_conf = map_body(pf.body_px, pf.body_conf, index)
    body = (body_conf > 0).any(axis=1)
    body_2d[body_conf <= 0] = np.nan
    notes += image_notes(body_2d, body_conf, pf.hands_px, pf.width, pf.height)

    # Hands: the file's components are two detections; geometry decides their side.
    wrist_px = body_2d[:, list(_WRIST)]
    forearm = np.nan_to_num(np.linalg.norm(wrist_px - body_2d[:, list(_ELBOW)], axis=-1))
    gate = np.maximum(HAND_GATE_FOREARMS * forearm.max(axis=1), MIN_GATE_PX)
    labels = np.broadcast_to(np.arange(N_HANDS), (T, N_HANDS))
    body_wrists_ok = body & np.isfinite(wrist_px).all(axis=(1, 2))
    side_of = assign_hands(
        pf.hands_px[:, :, HAND_WRIST], pf.hands_present, labels, wrist_px, body_wrists_ok, gate
    )
    hand_2d = np.full((T, N_HANDS, N_HAND_LANDMARKS, 2), np.nan)
    hand_conf = np.zeros((T, N_HANDS, N_HAND_LANDMARKS))
    t_idx, d_idx = np.nonzero(side_of >= 0)
    sides = side_of[t_idx, d_idx]
    hand_2d[t_idx, sides] = pf.hands_px[t_idx, d_idx]
    hand_conf[t_idx, sides] = pf.hands_conf[t_idx, d_idx]
    swapped = int((sides != d_idx).sum())
    if swapped:
        notes.append(f"pose_file: {swapped} hand(s) moved to the other side by the body geometry")
    dropped = int((pf.hands_present & (side_of < 0)).sum())
    if dropped:
        notes.append(f"pose_file: {dropped} hand(s) far from both wrists were dropped")
    seen_hand = hand_conf[..., HAND_WRIST] > 0  # (T, 2)

    if pf.world_m is not None:
        init_body, placed_notes = _placed_body(pf, index, body, K)
        notes += placed_notes
        # A world landmark the 2D detector is unsure of is the model's guess as well.
        init_body_conf = body_conf
    else:
        # A wrist the body detector missed is where its hand's wrist is.
        lift_2d, lift_conf = body_2d.copy(), body_conf.copy()
        for s, k in enumerate(_WRIST):
            fill = seen_hand[:, s] & ~(body_conf[:, k] >= MIN_KEYPOINT_CONF)
            lift_2d[fill, k] = hand_2d[fill, s, HAND_WRIST]
            lift_conf[fill, k] = hand_conf[fill, s, HAND_WRIST]
        lifted = lift_body(
            lift_2d,
            np.where(body[:, None], lift_conf, 0.0),
            K,
            pf.fps,
            hand_depth_m=hand_size_depth(hand_2d, hand_conf, seen_hand, K),
        )
        init_body = lifted.body_3d
        # The lift is the 2D keypoints with priors filled in: a start, not 3D evidence.
        init_body_conf = np.zeros(init_body.shape[:2])
        notes.append("pose_file: the layout has no world landmarks: the body is lifted from 2D")
        notes += list(lifted.notes)

    wrist_3d = init_body[:, list(_WRIST)]  # (T, 2, 3)
    if pf.hands_z is not None:
        hand_local, init_hand, local_conf = _hands_with_depth(pf, K, side_of, wrist_3d)
    else:
        forearm = wrist_3d - init_body[:, list(_ELBOW)]
        length = np.linalg.norm(forearm, axis=-1, keepdims=True)
        # (NaN where unknown or degenerate: the lift's wrist prior is then off)
        forearm_dir = np.divide(
            forearm, length, out=np.full_like(forearm, np.nan), where=length > 0
        )
        hands = lift_hands(hand_2d, hand_conf, seen_hand, K, pf.fps, wrist_3d[..., 2], forearm_dir)
        hand_local = np.where(hands.lifted[..., None, None], hands.local_3d, np.nan)
        init_hand = np.where(hands.lifted[..., None, None], hands.points_3d, np.nan)
        # A lifted hand's 3D is the 2D evidence with priors filled in: as trustworthy as
        # its keypoints.
        local_conf = np.where(hands.lifted, hand_conf.mean(axis=-1), 0.0)
        notes += list(hands.notes)
    counts = ", ".join(f"{SIDES[s]} hand {int(seen_hand[:, s].sum())}" for s in range(N_HANDS))
    notes.insert(1, f"pose_file: body in {int(body.sum())} frames, {counts}")
    return Observations(
        sequence=sequence,
        fps=pf.fps,
        image_size=(pf.width, pf.height),
        intrinsics=K,
        valid=body | seen_hand.any(axis=1),
        sources=("pose_file",),
        body_2d=body_2d,
        body_2d_conf=body_conf,
        hand_2d=hand_2d,
        hand_2d_conf=hand_conf,
        hand_local_3d=hand_local,
        hand_local_conf=local_conf,
        init_body_3d=init_body,
        init_body_3d_conf=init_body_conf,
        init_hand_3d=init_hand,
        notes=tuple(notes),
    )


def _placed_body(
    pf: PoseFile, index: list[int | None], body: np.ndarray, K: FloatArray
) -> tuple[FloatArray, list[str]]:
    """(T, K, 3) the world landmarks placed in the camera [m] (NaN where not placed).

    The world landmarks are placed by the translation that best reprojects them, then every
    keypoint MediaPipe saw (visibility at least :data:`MIN_PLACE_VISIBILITY`) moves along
    its depth onto its own pixel's ray: MediaPipe's metric skeleton does not reproject onto
    its own image keypoints (its arms are short: on football_holistic.pose the upper arm
    is 0.24 m against shoulders 0.33 m apart, and the placed elbows land 39 px from their
    keypoints), so its depths are kept and the image decides the rest, as for the hands.
    """
    assert pf.world_m is not None
    notes = []
    weight = np.where(pf.body_conf >= MIN_PLACE_VISIBILITY, pf.body_conf, 0.0)
    translation, reproj = place_in_camera(pf.world_m, pf.body_px, weight, K)
    world_k, _ = map_body(pf.world_m, pf.body_conf, index)
    placed_k = world_k + translation[:, None, :]
    pixels, visibility = map_body(pf.body_px, pf.body_conf, index)
    on_ray = back_project(pixels, placed_k[..., 2], K)
    init_body = np.where(
        ((visibility >= MIN_PLACE_VISIBILITY) & np.isfinite(on_ray).all(axis=-1))[..., None],
        on_ray,
        placed_k,
    )
    placed = np.isfinite(translation).all(axis=1)
    init_body[~(body & placed)] = np.nan
    if pf.world_rescaled:
        notes.append("pose_file: world landmarks were stored × image size; divided back")
    if placed.any():
        notes.append(
            f"pose_file: body placed in the camera with a median reprojection error of "
            f"{np.nanmedian(reproj[placed]):.1f} px"
        )
    return init_body, notes


def perspective_hands(
    pixels: FloatArray, relative_z: FloatArray, wrist_depth_m: FloatArray, K: FloatArray, width: int
) -> FloatArray:
    """(N, 21, 3) camera points [m] of hands given as MediaPipe gives them.

    Each landmark lies on its pixel's ray (``pixels`` (N, 21, 2) [px]) at the wrist's depth
    (``wrist_depth_m`` (N,)) plus its relative depth: ``relative_z`` (N, 21) is on the
    image's x scale (a fraction of ``width``), i.e. pixels at the hand's scale, turned into
    metres at the wrist's depth (``Δz · width · Z_wrist / f``). The landmarks then
    reproject exactly onto their pixels, unlike a weak-perspective reading that scales
    every pixel offset by the wrist's depth (7-10 mm, 4-5° of palm error at 2.5 m).
    """
    z = np.asarray(wrist_depth_m, dtype=np.float64)[:, None]
    rel_px = (relative_z - relative_z[:, :1]) * width
    depth = z + rel_px * z / K[0, 0]
    return back_project(pixels, depth, K)


def _hands_with_depth(
    pf: PoseFile, K: FloatArray, side_of: np.ndarray, wrist_3d: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Wrist-local (T, 2, 21, 3) and camera (T, 2, 21, 3) hands [m] with their (T, 2)
    confidence, from the file's pixels and relative depths at the body wrist's depth."""
    assert pf.hands_z is not None
    T = pf.hands_px.shape[0]
    hand_local = np.full((T, N_HANDS, N_HAND_LANDMARKS, 3), np.nan)
    init_hand = np.full_like(hand_local, np.nan)
    local_conf = np.zeros((T, N_HANDS))
    t_idx, d_idx = np.nonzero(side_of >= 0)
    sides = side_of[t_idx, d_idx]
    depth = wrist_3d[t_idx, sides, 2]
    ok = (
        np.isfinite(depth)
        & np.isfinite(pf.hands_z[t_idx, d_idx]).all(axis=1)
        & np.isfinite(pf.hands_px[t_idx, d_idx]).all(axis=(1, 2))
    )
    t_ok, d_ok, s_ok = t_idx[ok], d_idx[ok], sides[ok]
    points = perspective_hands(
        pf.hands_px[t_ok, d_ok], pf.hands_z[t_ok, d_ok], depth[ok], K, pf.z_width
    )
    init_hand[t_ok, s_ok] = points
    hand_local[t_ok, s_ok] = points - points[:, :1]
    local_conf[t_ok, s_ok] = 1.0
    return hand_local, init_hand, local_conf


def image_notes(
    body_2d: FloatArray, body_conf: FloatArray, hands_px: FloatArray, width: int, height: int
) -> list[str]:
    """Notes on where the keypoints lie in the header's image: a rotated recording (the
    body's vertical along the image's x axis, :data:`ROTATED_AXIS_DEG`), keypoints outside
    the image (which side), a clip that covers only a corner of the declared image."""
    notes = []
    seen = body_conf > 0
    up = body_up_px(body_2d, seen)  # (T, 2)
    has_up = np.isfinite(up).all(axis=1)
    angle = np.degrees(np.arctan2(np.abs(up[:, 0]), -up[:, 1]))  # 0 = image up
    tilted = has_up & (angle > ROTATED_AXIS_DEG)
    rotated = has_up.any() and tilted.sum() > ROTATED_FRAME_FRACTION * has_up.sum()
    if rotated:
        notes.append(
            f"pose_file: the body's vertical lies along the image's x axis in "
            f"{int(tilted.sum())} of {int(has_up.sum())} frames (median "
            f"{np.median(angle[has_up]):.0f}° from the image's up): a rotated recording? "
            "The lift and the torso frame assume an upright image"
        )
    if seen.any():
        x, y = body_2d[..., 0], body_2d[..., 1]
        sides = {
            "left of": seen & (x < 0),
            "right of": seen & (x > width),
            "above": seen & (y < 0),
            "below": seen & (y > height),
        }
        outside = np.logical_or.reduce(list(sides.values()))
        if outside.sum() > OUTSIDE_IMAGE_NOTE_FRACTION * seen.sum():
            where = ", ".join(f"{k} it" for k, m in sides.items() if m.any())
            cropped = "" if rotated else " (the person is cropped by the frame)"
            notes.append(
                f"pose_file: {100 * outside.sum() / seen.sum():.0f}% of the body keypoints lie "
                f"outside the header's {width}x{height} image ({where}){cropped}"
            )
    points = np.concatenate([body_2d[seen], hands_px[np.isfinite(hands_px).all(axis=-1)]])
    if points.shape[0] > 1:
        span = points.max(axis=0) - points.min(axis=0)
        if np.all(span < SMALL_EXTENT_FRACTION * np.array([width, height])):
            notes.append(
                f"pose_file: every keypoint lies within {span[0]:.0f}x{span[1]:.0f} px of the "
                f"header's {width}x{height} image: the header's size (and the default camera "
                "taken from it) may be wrong; set observer.focal_px if known"
            )
    return notes


def turned_upright(pf: PoseFile) -> PoseFile:
    """The file's keypoints turned by quarter turns so the body's vertical points up the
    image, when a rotated recording has it along the image's x axis or upside down in
    most frames (:mod:`.upright`): pixels about the image's centre (the default camera's
    principal point; width and height swap), the camera-aligned world landmarks about the
    depth axis; MediaPipe's relative hand depth keeps its pixel scale."""
    index = body_index_map(pf.body_names)
    body_2d, body_conf = map_body(pf.body_px, pf.body_conf, index)
    seen = body_conf > 0
    body_2d[~seen] = np.nan
    k = upright_quarter_turns(body_2d, seen)
    if k == 0:
        return pf
    W, H = turned_size(k, pf.width, pf.height)
    return replace(
        pf,
        width=W,
        height=H,
        body_px=turn_px(pf.body_px, k, pf.width, pf.height),
        hands_px=turn_px(pf.hands_px, k, pf.width, pf.height),
        world_m=None if pf.world_m is None else turn_camera_xy(pf.world_m, k),
        depth_width=pf.z_width,
        quarter_turns=k,
    )
