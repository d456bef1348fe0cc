"""The ``pose_file`` observer: pose-format ``.pose`` files of the sign-language-processing
ecosystem (read with the ``pose-format`` package).

Layouts, recognised by their component names (points are mapped by name, see
:mod:`.mediapipe_layout`):

- **MediaPipe Holistic** ("MP-v0.2"): ``POSE_LANDMARKS`` 33, ``FACE_LANDMARKS``,
  ``LEFT_HAND_LANDMARKS`` / ``RIGHT_HAND_LANDMARKS`` 21, ``POSE_WORLD_LANDMARKS`` 33;
- the **reduced** Holistic layout of older files (``POSE_LANDMARKS`` without face and hand
  points, no world landmarks);
- **OpenPose** exports (``pose_keypoints_2d`` BODY_25, ``hand_left_keypoints_2d`` /
  ``hand_right_keypoints_2d``; XYC only).

Image components are in pixels. The world landmarks of Holistic files were multiplied by
the image width (x) and height (y) on export; the reader detects that (no human is
metres wide) and divides them back. With world landmarks the body is placed in the camera
as in the ``video`` observer (root translation that best reprojects them), and each hand's
wrist-local 3D comes from its pixels and MediaPipe's relative depth (x scale), converted
to metres at the placed wrist's depth. Layouts without 3D provide 2D evidence only (no
``init_body_3d``). Hands are assigned to the person's wrists by geometry like the video
observer's; the file's left/right labels decide only in frames without a body. Masked
points (a hand MediaPipe did not find) have confidence 0.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from retarget_framework.errors import ConfigError, InputError, PluginError, choices
from retarget_framework.plugins import ConfigEntry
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
from retarget_plugins.observers.mediapipe_layout import body_index_map, map_body
from retarget_plugins.observers.video import (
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
}
# World landmarks are hip-centred metres: no body point lies 5 m from the hips, while the
# export quirk (x · width, y · height) puts shoulders hundreds of "metres" away.
WORLD_QUIRK_THRESHOLD_M = 5.0
OUTSIDE_IMAGE_NOTE_FRACTION = 0.2  # note a likely rotated recording above this fraction
_WRIST = (BODY_KEYPOINTS.index("left_wrist"), BODY_KEYPOINTS.index("right_wrist"))
_ELBOW = (BODY_KEYPOINTS.index("left_elbow"), BODY_KEYPOINTS.index("right_elbow"))


@dataclass
class PoseFileObserverConfig:
    """Schema of ``observer=pose_file``.

    Attributes:
        path: a ``.pose`` file, or a directory whose ``*.pose`` files are each a sequence.
        focal_px: camera focal length [px]; ``None`` estimates ``sqrt(W² + H²)``.
        person: index of the person to read in multi-person files.
    """

    _target_: str = "retarget_plugins.observers.pose_file.PoseFileObserver"
    path: str = "???"
    focal_px: float | None = None
    person: int = 0


def config_entries() -> list[ConfigEntry]:
    """This module's entries for the observers' registration hook."""
    return [
        ConfigEntry(
            group="observer",
            name="pose_file",
            node=PoseFileObserverConfig,
            description="pose-format .pose files (MediaPipe Holistic, reduced or OpenPose "
            "layout): a file or a directory of them",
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
    hands_px: FloatArray  # (T, 2, 21, 2) file's left/right hand components [px]
    hands_z: FloatArray | None  # (T, 2, 21) MediaPipe relative depth (x scale), if any
    hands_present: np.ndarray  # (T, 2) bool
    world_m: FloatArray | None  # (T, P, 3) hip-centred [m], if the layout has it
    world_rescaled: bool  # the export quirk was undone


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
    hands_z = np.full((T, N_HANDS, N_HAND_LANDMARKS), np.nan) if dims >= 3 else None
    present = np.zeros((T, N_HANDS), dtype=bool)
    for side, name in enumerate((left_name, right_name)):
        v, cc, header_comp = comp(name)
        if v.shape[1] != N_HAND_LANDMARKS:
            raise InputError(
                f"{path}: component {name} has {v.shape[1]} points, expected {N_HAND_LANDMARKS}"
            )
        present[:, side] = (cc > 0).all(axis=1)
        hands_px[present[:, side], side] = v[present[:, side], :, :2]
        if hands_z is not None and "Z" in header_comp.format:
            hands_z[present[:, side], side] = v[present[:, side], :, 2]
    if not present.any():
        raise InputError(
            f"{path}: no hand in any of its {T} frames ({left_name} and {right_name} are "
            "masked throughout); the retargeting needs hand evidence"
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
        layout=layout if world is not None or layout == "openpose" else "holistic (reduced)",
        fps=fps,
        width=width,
        height=height,
        body_px=body_v[..., :2],
        body_conf=body_c,
        body_names=tuple(body_comp.points),
        hands_px=hands_px,
        hands_z=hands_z,
        hands_present=present,
        world_m=world,
        world_rescaled=rescaled,
    )


def observations_from_pose_file(pf: PoseFile, K: FloatArray, sequence: str) -> Observations:
    """Camera geometry, hand sides and 3D from one read file."""
    T = pf.body_px.shape[0]
    notes = [f"pose_file: {pf.path.name}, {pf.layout} layout, {T} frames at {pf.fps:.2f} fps"]
    index = body_index_map(pf.body_names)
    missing = [k for k, i in zip(BODY_KEYPOINTS, index, strict=True) if i is None]
    if missing and missing != ["neck"]:
        notes.append(f"pose_file: the layout lacks body keypoints {missing} (confidence 0)")
    body_2d, body_conf = map_body(pf.body_px, pf.body_conf, index)
    body = (body_conf > 0).any(axis=1)
    body_2d[body_conf <= 0] = np.nan
    seen = body_conf > 0
    outside = seen & (
        (body_2d[..., 0] < 0)
        | (body_2d[..., 0] > pf.width)
        | (body_2d[..., 1] < 0)
        | (body_2d[..., 1] > pf.height)
    )
    if seen.any() and outside.sum() > OUTSIDE_IMAGE_NOTE_FRACTION * seen.sum():
        notes.append(
            f"pose_file: {100 * outside.sum() / seen.sum():.0f}% of the body keypoints lie "
            f"outside the header's {pf.width}x{pf.height} image (a rotated recording?)"
        )

    init_body = None
    if pf.world_m is not None:
        weight = np.where(pf.body_conf >= MIN_PLACE_VISIBILITY, pf.body_conf, 0.0)
        translation, reproj = place_in_camera(pf.world_m, pf.body_px, weight, K)
        world_k, _ = map_body(pf.world_m, pf.body_conf, index)
        init_body = world_k + translation[:, None, :]
        placed = np.isfinite(translation).all(axis=1)
        init_body[~(body & placed)] = np.nan
        if pf.world_rescaled:
            notes.append("pose_file: world landmarks were stored × image size; divided back")
        if placed.any():
            notes.append(
                f"pose_file: body placed in the camera with a median reprojection error of "
                f"{np.nanmedian(reproj[placed]):.1f} px"
            )
    else:
        notes.append("pose_file: the layout has no world landmarks: 2D evidence only")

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
    hand_conf[t_idx, sides] = 1.0
    swapped = int((sides != d_idx).sum())
    if swapped:
        notes.append(f"pose_file: {swapped} hand(s) moved to the other side by the body geometry")
    dropped = int((pf.hands_present & (side_of < 0)).sum())
    if dropped:
        notes.append(f"pose_file: {dropped} hand(s) far from both wrists were dropped")

    hand_local = init_hand = local_conf = None
    if init_body is not None and pf.hands_z is not None:
        hand_local = np.full((T, N_HANDS, N_HAND_LANDMARKS, 3), np.nan)
        init_hand = np.full_like(hand_local, np.nan)
        local_conf = np.zeros((T, N_HANDS))
        depth = init_body[t_idx, np.asarray(_WRIST)[sides], 2]
        ok = np.isfinite(depth) & np.isfinite(pf.hands_z[t_idx, d_idx]).all(axis=1)
        t_ok, d_ok, s_ok, z_ok = t_idx[ok], d_idx[ok], sides[ok], depth[ok]
        px = np.concatenate(
            [pf.hands_px[t_ok, d_ok] - K[:2, 2], pf.hands_z[t_ok, d_ok, :, None] * pf.width],
            axis=-1,
        )
        # Pixels (and the x-scaled relative depth) at the wrist's depth: metres = px·Z/f.
        local = (px - px[:, :1]) * (z_ok / K[0, 0])[:, None, None]
        ray = np.concatenate([px[:, 0, :2] / np.diag(K)[:2], np.ones((ok.sum(), 1))], axis=-1)
        hand_local[t_ok, s_ok] = local
        local_conf[t_ok, s_ok] = 1.0
        init_hand[t_ok, s_ok] = local + (ray * z_ok[:, None])[:, None, :]
    seen_hand = hand_conf[..., 0] > 0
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
        init_hand_3d=init_hand,
        notes=tuple(notes),
    )


class PoseFileObserver(Observer):
    """One sequence per ``.pose`` file (its stem); every file is read and checked up front."""

    def __init__(self, path: str, focal_px: float | None = None, person: int = 0) -> None:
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
            raise InputError(f"observer.path={path!r}: no such file or directory")
        self.path = root
        self.focal_px = None if focal_px is None else float(focal_px)
        self.person = int(person)
        # Reading everything now means a bad file fails the run before it writes anything.
        self._files = {f.stem: read_pose_file(f, self.person) for f in files}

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
            f"person={self.person}, sequences={self.sequences()!r})"
        )
