"""The ``pose_file`` observer: pose-format ``.pose`` files of the sign-language-processing
ecosystem (read with the ``pose-format`` package).

Layouts, recognised by their component names (points are mapped by name, see
:mod:`.mediapipe_layout`):

- **MediaPipe Holistic** ("MP-v0.2"): ``POSE_LANDMARKS`` 33, ``FACE_LANDMARKS``,
  ``LEFT_HAND_LANDMARKS`` / ``RIGHT_HAND_LANDMARKS`` 21, ``POSE_WORLD_LANDMARKS`` 33;
- the **reduced** Holistic layout of older files (``POSE_LANDMARKS`` 8, face 128, hands;
  no world landmarks);
- **OpenPose** exports (``pose_keypoints_2d`` BODY_25, ``face_keypoints_2d`` 70,
  ``hand_left_keypoints_2d`` / ``hand_right_keypoints_2d``; XYC only);
- **COCO-WholeBody** from MMPose (``BODY`` 23, ``FACE`` 68, ``LEFT_HAND`` / ``RIGHT_HAND``
  21; XYC only).

Image components are in pixels. The world landmarks of Holistic files were multiplied by
the image width (x) and height (y) on export; the reader detects that (no human is
metres wide) and divides them back. With world landmarks the body is placed in the camera
as in the ``video`` observer (root translation that best reprojects them). Layouts
without them are **lifted from 2D** (:mod:`.lift2d`: known segment lengths, the default
camera, pose priors and temporal continuity) into the same frame-wise 3D initialisation,
so every reconstruction runs on them.

Hands are assigned to the person's wrists by geometry like the video observer's; the
file's left/right labels decide only in frames without a body. A hand is present where
at least :data:`MIN_HAND_POINTS` of its points are unmasked with a mean confidence of at
least :data:`MIN_HAND_CONFIDENCE` (MMPose never masks a point: an unseen hand comes with
confidences near 0); its 2D confidences are the file's. Wrist-local 3D hands: where the
layout has MediaPipe's relative depth (Holistic, full or reduced), each landmark is
back-projected along its pixel's ray to the wrist's depth plus its relative depth (x
scale, converted to metres at the wrist's depth); XYC layouts lift the hand from its 2D
with the rig's average hand (:func:`.lift2d.hands.lift_hands`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from retarget_framework.errors import ConfigError, InputError, PluginError, choices
from retarget_framework.plugins import ConfigEntry
from retarget_framework.ranges import at_least, greater, ranges
from retarget_framework.safe_load import not_a_file
from retarget_framework.stages.observer import Observer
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
    default_intrinsics,
    place_in_camera,
)

__all__ = ["PoseFileObserver", "PoseFileObserverConfig", "config_entries", "read_pose_file"]

SUFFIX = ".pose"
# Layout name -> (body component, left hand, right hand, world component or None).
LAYOUTS: dict[str, tuple[str, str, str, str | None]] = {
    "holistic": (
        "POSE_LANDMARKS",
        "LEFT_HAND_LANDMARKS",
        "RIGHT_HAND_LANDMARKS",
        "POSE_WORLD_LANDMARKS",
    ),
    "openpose": ("pose_keypoints_2d", "hand_left_keypoints_2d", "hand_right_keypoints_2d", None),
    "coco-wholebody": ("BODY", "LEFT_HAND", "RIGHT_HAND", None),
}
# World landmarks are hip-centred metres: no body point lies 5 m from the hips, while the
# export quirk (x · width, y · height) puts shoulders hundreds of "metres" away.
WORLD_QUIRK_THRESHOLD_M = 5.0
# A hand is present in a frame when this fraction of its points is unmasked and their
# mean confidence is at least MIN_HAND_CONFIDENCE (MMPose and OpenPose report an unseen
# hand as points of confidence ~0.01 rather than masking them).
MIN_HAND_POINTS = 0.8
MIN_HAND_CONFIDENCE = 0.2
OUTSIDE_IMAGE_NOTE_FRACTION = 0.2  # note keypoints outside the image above this fraction
# The keypoints of a whole clip spanning less than this fraction of the declared image in
# both directions suggest a wrong header (the default camera comes from it).
SMALL_EXTENT_FRACTION = 0.3
_WRIST = (BODY_KEYPOINTS.index("left_wrist"), BODY_KEYPOINTS.index("right_wrist"))
_ELBOW = (BODY_KEYPOINTS.index("left_elbow"), BODY_KEYPOINTS.index("right_elbow"))


@ranges(
    focal_px=greater(0.0, "[px]"),
    person=at_least(0, "a person index in the file"),
)
@dataclass
class PoseFileObserverConfig:
    """Schema of ``observer=pose_file``.

    Attributes:
        path: a ``.pose`` file, or a directory whose ``*.pose`` files are each a sequence.
        focal_px: camera focal length [px]; ``None`` estimates ``sqrt(W² + H²)``.
        person: index of the person to read in multi-person files.
        upright: turn the keypoints of a rotated recording upright (:func:`turned_upright`).
    """

    _target_: str = "retarget_plugins.observers.pose_file.PoseFileObserver"
    path: str = "???"
    focal_px: float | None = None
    person: int = 0
    upright: bool = True


def config_entries() -> list[ConfigEntry]:
    """This module's entries for the observers' registration hook."""
    return [
        ConfigEntry(
            group="observer",
            name="pose_file",
            node=PoseFileObserverConfig,
            description="pose-format .pose files (MediaPipe Holistic, its reduced layout, "
            "OpenPose or COCO-WholeBody; 2D-only layouts lifted to 3D): a file or a directory",
        )
    ]


@dataclass(frozen=True)
class PoseFile:
    """What the reader extracts from one file (one person), in pixels / metres."""

    path: Path
    layout: str
    fps: float
    width: int
    height: int
    body_px: FloatArray  # (T, P, 2) body component [px]
    body_conf: FloatArray  # (T, P) 0 where masked
    body_names: tuple[str, ...]  # (P,)
    hands_px: FloatArray  # (T, 2, 21, 2) file's left/right hand components [px], NaN unseen
    hands_conf: FloatArray  # (T, 2, 21) their confidences, 0 where masked or not present
    hands_z: FloatArray | None  # (T, 2, 21) MediaPipe relative depth (x scale), if any
    hands_present: np.ndarray  # (T, 2) bool
    world_m: FloatArray | None  # (T, P, 3) hip-centred [m], if the layout has it
    world_rescaled: bool  # the export quirk was undone
    # The image width MediaPipe's relative hand depth is a fraction of [px]: the file's
    # width, also after the keypoints were turned upright (which swaps width and height).
    depth_width: int = 0
    quarter_turns: int = 0  # quarter turns applied by turned_upright() (0: as recorded)

    @property
    def z_width(self) -> int:
        return self.depth_width or self.width


def _component_slices(header: Any) -> dict[str, tuple[slice, Any]]:
    out: dict[str, tuple[slice, Any]] = {}
    start = 0
    for comp in header.components:
        n = len(comp.points)
        out[comp.name] = (slice(start, start + n), comp)
        start += n
    return out


def read_pose_file(path: Path, person: int = 0) -> PoseFile:
    """Read and validate one ``.pose`` file.

    Raises:
        InputError: unreadable or not pose-format, unknown layout, wrong point counts, no
            such person, NaN in unmasked points, invalid fps or image size, no hand in any
            frame.
        PluginError: the ``pose-format`` package is not installed.
    """
    try:
        from pose_format import Pose
    except ImportError as exc:
        raise PluginError(
            f"observer=pose_file needs the 'pose-format' package ({exc}); install the "
            "project's 'video' extra: pip install -e '.[video]'"
        ) from exc
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read the file ({exc})") from exc
    if not raw:
        raise InputError(f"{path}: the file is empty")
    try:
        pose = Pose.read(raw)
    except Exception as exc:  # the binary parser raises struct/value/index errors
        raise InputError(
            f"{path}: not a readable pose-format .pose file ({type(exc).__name__}: {exc})"
        ) from exc
    comps = _component_slices(pose.header)
    layout = next(
        (name for name, parts in LAYOUTS.items() if all(p in comps for p in parts[:3])), None
    )
    if layout is None:
        wanted = "; ".join(f"{k}: {', '.join(v[:3])}" for k, v in LAYOUTS.items())
        raise InputError(
            f"{path}: unknown .pose layout with components {list(comps)}; expected ({wanted})"
        )
    body_name, left_name, right_name, world_name = LAYOUTS[layout]
    data = pose.body.data
    conf = np.asarray(pose.body.confidence, dtype=np.float64)
    if data.ndim != 4 or conf.shape != data.shape[:3]:
        raise InputError(
            f"{path}: pose body data has shape {data.shape} and confidence {conf.shape}; "
            "expected (frames, people, points, dims) and (frames, people, points)"
        )
    T, people, points, dims = data.shape
    if T == 0:
        raise InputError(f"{path}: the file holds no frame")
    if not 0 <= person < people:
        raise InputError(f"{path}: observer.person={person} but the file holds {people} people")
    total = sum(len(c.points) for _, c in comps.values())
    if points != total:
        raise InputError(f"{path}: the body has {points} points, the header declares {total}")
    mask = np.ma.getmaskarray(data)[:, person].any(axis=-1)  # (T, N)
    values = np.ma.getdata(data)[:, person].astype(np.float64)  # (T, N, D)
    c = np.where(mask, 0.0, conf[:, person])
    bad = ~mask & ~np.isfinite(values).all(axis=-1)
    if bad.any() or not np.isfinite(c).all():
        t, n = np.argwhere(bad | ~np.isfinite(c))[0]
        name = next(k for k, (sl, _) in comps.items() if sl.start <= n < sl.stop)
        raise InputError(f"{path}: NaN or inf in component {name} at frame {t}")
    c = np.clip(c, 0.0, 1.0)
    fps = float(pose.body.fps)
    width, height = int(pose.header.dimensions.width), int(pose.header.dimensions.height)
    if not (np.isfinite(fps) and fps > 0):
        raise InputError(f"{path}: invalid frame rate {fps} in the file")
    if width <= 0 or height <= 0:
        raise InputError(f"{path}: invalid image size {width}x{height} in the header")

    def comp(name: str) -> tuple[FloatArray, FloatArray, Any]:
        sl, header_comp = comps[name]
        return values[:, sl], c[:, sl], header_comp

    body_v, body_c, body_comp = comp(body_name)
    hands_px = np.full((T, N_HANDS, N_HAND_LANDMARKS, 2), np.nan)
    hands_conf = np.zeros((T, N_HANDS, N_HAND_LANDMARKS))
    hands_z = None
    present = np.zeros((T, N_HANDS), dtype=bool)
    for side, name in enumerate((left_name, right_name)):
        v, cc, header_comp = comp(name)
        if v.shape[1] != N_HAND_LANDMARKS:
            raise InputError(
                f"{path}: component {name} has {v.shape[1]} points, expected {N_HAND_LANDMARKS}"
            )
        unmasked = cc > 0
        present[:, side] = (unmasked.mean(axis=1) >= MIN_HAND_POINTS) & (
            cc.mean(axis=1) >= MIN_HAND_CONFIDENCE
        )
        keep = present[:, side, None] & unmasked  # (T, 21)
        hands_px[:, side] = np.where(keep[..., None], v[..., :2], np.nan)
        hands_conf[:, side] = np.where(keep, cc, 0.0)
        if dims >= 3 and "Z" in header_comp.format:
            if hands_z is None:
                hands_z = np.full((T, N_HANDS, N_HAND_LANDMARKS), np.nan)
            hands_z[:, side] = np.where(keep, v[..., 2], np.nan)
    if not present.any():
        raise InputError(
            f"{path}: no hand in any of its {T} frames ({left_name} and {right_name} are "
            f"masked throughout, or hold fewer than {MIN_HAND_POINTS:.0%} unmasked points "
            f"with a mean confidence of {MIN_HAND_CONFIDENCE}); the retargeting needs hand "
            "evidence"
        )
    world = None
    rescaled = False
    if world_name is not None and world_name in comps:
        w, wc, _ = comp(world_name)
        if w.shape[1] != body_v.shape[1] or dims < 3:
            raise InputError(
                f"{path}: {world_name} has {w.shape[1]} points of {dims} dims, expected "
                f"{body_v.shape[1]} points with x, y, z"
            )
        world = w[..., :3].copy()
        world[wc <= 0] = np.nan
        if np.nanmedian(np.abs(world[..., :2])) > WORLD_QUIRK_THRESHOLD_M:
            world[..., 0] /= width
            world[..., 1] /= height
            rescaled = True
    return PoseFile(
        path=path,
        layout=layout if world is not None or layout != "holistic" else "holistic (reduced)",
        fps=fps,
        width=width,
        height=height,
        body_px=body_v[..., :2],
        body_conf=body_c,
        body_names=tuple(body_comp.points),
        hands_px=hands_px,
        hands_conf=hands_conf,
        hands_z=hands_z,
        hands_present=present,
        world_m=world,
        world_rescaled=rescaled,
    )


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


class PoseFileObserver(Observer):
    """One sequence per ``.pose`` file (its stem); every file is read and checked up front."""

    def __init__(
        self, path: str, focal_px: float | None = None, person: int = 0, upright: bool = True
    ) -> None:
        if not path or path == "???":
            raise ConfigError("observer=pose_file needs observer.path=<.pose file or directory>")
        if focal_px is not None and not (np.isfinite(focal_px) and focal_px > 0):
            raise ConfigError(f"observer.focal_px must be a positive number [px], got {focal_px}")
        if int(person) < 0:
            raise ConfigError(f"observer.person must be >= 0, got {person}")
        root = Path(path).expanduser()
        if root.is_dir():
            files = sorted(root.glob(f"*{SUFFIX}"))
            if not files:
                raise InputError(f"observer.path={path!r}: the directory holds no *{SUFFIX} file")
        elif root.is_file():
            files = [root]
        else:
            why = not_a_file(root, f"a {SUFFIX} file or a directory of them")
            raise InputError(f"observer.path={path!r}: {why}")
        self.path = root
        self.focal_px = None if focal_px is None else float(focal_px)
        self.person = int(person)
        self.upright = bool(upright)
        # Reading everything now means a bad file fails the run before it writes anything.
        self._files = {f.stem: read_pose_file(f, self.person) for f in files}
        if self.upright:
            self._files = {stem: turned_upright(pf) for stem, pf in self._files.items()}

    def sequences(self) -> list[str]:
        return list(self._files)

    def observe(self, sequence: str) -> Observations:
        pf = self._files.get(sequence)
        if pf is None:
            raise ConfigError(
                f"pose_file observer has no sequence {sequence!r}; valid: {choices(self._files)}"
            )
        K = default_intrinsics(pf.width, pf.height, self.focal_px)
        obs = observations_from_pose_file(pf, K, sequence)
        if self.focal_px is None:
            note = (
                f"pose_file: focal length estimated as sqrt(W²+H²) = {K[0, 0]:.0f} px "
                "(set observer.focal_px=<px> if known)"
            )
            obs = replace(obs, notes=(*obs.notes, note))
        return obs

    def __repr__(self) -> str:
        return (
            f"PoseFileObserver(path={str(self.path)!r}, focal_px={self.focal_px}, "
            f"person={self.person}, upright={self.upright}, sequences={self.sequences()!r})"
        )
