"""Reading a pose-format ``.pose`` file: its layout, one person's body and hand keypoints
and world landmarks, checked, as a :class:`PoseFile`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from retarget_framework.errors import InputError, PluginError
from retarget_framework.types import N_HAND_LANDMARKS, N_HANDS, FloatArray

__all__ = ["PoseFile", "read_pose_file"]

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
