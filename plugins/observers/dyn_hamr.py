"""The ``dyn_hamr`` observer: Dyn-HaMR's 2D hand landmarks and wrist-local 3D hand geometry.

Inputs (ZhengdiYu/Dyn-HaMR, ``reference/formats.md`` §4):

- ``track_preds/<seq>/<tid>/<frame>_keypoints.json`` = ``{"people": [{"pose_keypoints_2d":
  21×[x, y, conf]}]}`` (flat 63 numbers or nested), OpenPose order, pixels; track
  ``000`` is the left hand and ``001`` the right (Dyn-HaMR asserts tid == is_right).
- ``<seq>_<iter>_world_results.npz`` (the highest iteration found, or ``observer.results``):
  MANO parameters per hand track (``trans``, ``root_orient``, ``pose_body``, ``betas``,
  ``is_right`` (B, T)), the world→camera ``cam_R`` (B, T, 3, 3) / ``cam_t`` (B, T, 3) and
  ``intrins`` (T, 4) = fx, fy, cx, cy.

The 21 3D joints are not saved: Dyn-HaMR recomputes them with MANO, which this project
cannot ship. Export them into the results file as ``joints`` (B, T, 21, 3), world metres,
OpenPose order, as ``body_model/utils.py::run_mano`` returns them (left hands already
un-mirrored), or as ``joints_camera`` (B, T, 21, 3) in camera coordinates; the observer
then gives ``hand_local_3d`` (wrist-centred, camera axes). Without them it gives the 2D
landmarks only and says so in ``notes``.

Confidences: the landmarks' own (below ``observer.min_conf`` → 0; Dyn-HaMR itself uses
0.4). Wrist-local 3D gets confidence 1 in frames where that hand's 2D was observed and 0
where Dyn-HaMR's motion prior filled it in. A frame is valid when either hand was seen.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from retarget_framework.errors import ConfigError, InputError, choices
from retarget_framework.plugins import ConfigEntry
from retarget_framework.ranges import at_least, between, greater, ranges
from retarget_framework.safe_load import as_float_array, load_npz
from retarget_framework.stages.observer import Observer
from retarget_framework.types import (
    LEFT,
    N_HAND_LANDMARKS,
    N_HANDS,
    RIGHT,
    FloatArray,
    Observations,
)

__all__ = ["DynHamrConfig", "DynHamrObserver", "config_entries", "find_results", "read_tracks"]

DEFAULT_FPS = 30.0  # [frames/s] Dyn-HaMR's files carry no frame rate
TRACK_SIDES = {"000": LEFT, "001": RIGHT}  # tid == is_right
TRACK_PREDS = "track_preds"
KEYPOINTS_SUFFIX = "_keypoints.json"
N_MANO_POSE = 45  # 15 joints × 3 axis-angle
N_MANO_BETAS = 10
_RESULTS_NAME = r"^{seq}_(\d+)_world_results\.npz$"


@ranges(
    frames=at_least(1, "[frames]"),
    first_frame=at_least(0, "a frame index"),
    min_conf=between(0.0, 1.0, "a confidence"),
    fps=greater(0.0, "[frames/s]"),
    focal_px=greater(0.0, "[px]"),
)
@dataclass
class DynHamrConfig:
    """Schema of ``observer=dyn_hamr``.

    Attributes:
        path: Dyn-HaMR's output directory (holding ``track_preds/``), ``track_preds/``
            itself, or one sequence's directory (holding ``000/``, ``001/``).
        sequence: which sequence under ``track_preds/``; required when there are several.
        results: the ``*_world_results.npz`` to read; default the highest iteration under
            ``path``. ``"none"`` reads the 2D landmarks only.
        frames: the sequence length; default the results' length, else the last
            keypoint file's frame + 1.
        first_frame: the frame number of the video's first frame in the file names.
        min_conf: landmarks below this confidence get confidence 0.
        fps, focal_px, image_size, principal_px: as for ``observer=sam3d_body``; the
            focal length and principal point default to the results' ``intrins``, the image
            size has no default (Dyn-HaMR does not save it).
    """

    _target_: str = "retarget_plugins.observers.dyn_hamr.DynHamrObserver"
    path: str = "???"
    sequence: str | None = None
    results: str | None = None
    frames: int | None = None
    first_frame: int = 0
    min_conf: float = 0.0
    fps: float = DEFAULT_FPS
    focal_px: float | None = None
    image_size: list[int] | None = None
    principal_px: list[float] | None = None


def config_entries() -> list[ConfigEntry]:
    """This module's entries for the observers' registration hook."""
    return [
        ConfigEntry(
            group="observer",
            name="dyn_hamr",
            node=DynHamrConfig,
            description="saved Dyn-HaMR outputs: 2D hand landmarks with confidences and "
            "wrist-local 3D hands (from exported MANO joints)",
        )
    ]


def _sequence_dir(path: Path, sequence: str | None) -> Path:
    """The ``track_preds/<seq>`` directory holding the track folders."""
    if not path.is_dir():
        raise InputError(f"observer.path={str(path)!r} is not a directory")
    if any((path / tid).is_dir() for tid in TRACK_SIDES):
        if sequence is not None and sequence != path.name:
            raise ConfigError(
                f"observer.path={str(path)!r} is the sequence {path.name!r}, but "
                f"observer.sequence={sequence!r}"
            )
        return path
    root = path / TRACK_PREDS if (path / TRACK_PREDS).is_dir() else path
    names = sorted(d.name for d in root.iterdir() if d.is_dir())
    if sequence is not None:
        if sequence not in names:
            raise InputError(f"{root}: no sequence {sequence!r}; it has {choices(names)}")
        return root / sequence
    seqs = [n for n in names if any((root / n / tid).is_dir() for tid in TRACK_SIDES)]
    if len(seqs) == 1:
        return root / seqs[0]
    if not seqs:
        raise InputError(
            f"{path}: no Dyn-HaMR track predictions found; expected "
            f"{TRACK_PREDS}/<seq>/000|001/<frame>{KEYPOINTS_SUFFIX}"
        )
    raise ConfigError(
        f"{root} holds several sequences; choose observer.sequence from {choices(seqs)}"
    )


def _read_keypoints(file: Path) -> FloatArray | None:
    """(21, 3) x, y [px], conf of the one hand in a keypoints file; None if nobody."""
    try:
        content = json.loads(file.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{file}: not valid JSON ({exc})") from exc
    people = content.get("people") if isinstance(content, dict) else None
    if not isinstance(people, list):
        raise InputError(f"{file}: missing key 'people' (a list); expected {{'people': [...]}}")
    if not people:
        return None
    person = people[0]
    if not isinstance(person, dict) or "pose_keypoints_2d" not in person:
        raise InputError(f"{file}: people[0] has no 'pose_keypoints_2d'")
    try:
        points = np.asarray(person["pose_keypoints_2d"], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{file}: pose_keypoints_2d is not numeric ({exc})") from exc
    if points.size != N_HAND_LANDMARKS * 3:
        raise InputError(
            f"{file}: pose_keypoints_2d has {points.size} numbers, expected "
            f"{N_HAND_LANDMARKS}×3 (x, y, conf)"
        )
    points = points.reshape(N_HAND_LANDMARKS, 3)
    if not np.all(np.isfinite(points)):
        raise InputError(f"{file}: pose_keypoints_2d contains NaN or inf")
    if points[:, 2].min() < 0 or points[:, 2].max() > 1:
        raise InputError(f"{file}: confidences must lie in [0, 1]")
    return points


def read_tracks(seq_dir: Path, first_frame: int) -> dict[int, dict[int, FloatArray]]:
    """{side: {frame: (21, 3)}} from the track folders; frames relative to ``first_frame``."""
    tracks: dict[int, dict[int, FloatArray]] = {LEFT: {}, RIGHT: {}}
    for tid, side in TRACK_SIDES.items():
        folder = seq_dir / tid
        if not folder.is_dir():
            continue
        for file in sorted(folder.glob(f"*{KEYPOINTS_SUFFIX}")):
            stem = file.name[: -len(KEYPOINTS_SUFFIX)]
            if not stem.isdigit():
                raise InputError(
                    f"{file}: expected <frame number>{KEYPOINTS_SUFFIX}, got {file.name!r}"
                )
            frame = int(stem) - first_frame
            if frame < 0:
                raise InputError(
                    f"{file}: frame {int(stem)} precedes observer.first_frame={first_frame}"
                )
            points = _read_keypoints(file)
            if points is not None:
                tracks[side][frame] = points
    others = sorted(d.name for d in seq_dir.iterdir() if d.is_dir() and d.name not in TRACK_SIDES)
    if not tracks[LEFT] and not tracks[RIGHT]:
        raise InputError(
            f"{seq_dir}: no hand found in any frame (no {TRACK_SIDES} track with people in "
            f"its *{KEYPOINTS_SUFFIX})" + (f"; other folders: {others}" if others else "")
        )
    return tracks


def find_results(path: Path, sequence: str) -> Path | None:
    """The highest-iteration ``<seq>_<iter>_world_results.npz`` under ``path``, if any."""
    pattern = re.compile(_RESULTS_NAME.format(seq=re.escape(sequence)))
    found = [
        (int(m.group(1)), f)
        for f in path.rglob("*_world_results.npz")
        if (m := pattern.match(f.name))
    ]
    return max(found)[1] if found else None


def _array(
    members: dict[str, Any], key: str, file: Path, shape: tuple[int | None, ...]
) -> FloatArray:
    if key not in members:
        raise InputError(f"{file}: missing key {key!r}; it has {sorted(members)}")
    value = as_float_array(members[key], f"{file}[{key!r}]")
    if value.ndim != len(shape) or any(
        s is not None and s != v for s, v in zip(shape, value.shape, strict=True)
    ):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise InputError(f"{file}[{key!r}] has shape {value.shape}, expected {want}")
    if not np.all(np.isfinite(value)):
        raise InputError(f"{file}[{key!r}] contains NaN or inf")
    return value


@dataclass(frozen=True)
class _Results:
    frames: int
    side_of_track: tuple[int, ...]  # (B,) LEFT/RIGHT
    intrins: FloatArray | None  # (T, 4) fx, fy, cx, cy
    joints_camera: FloatArray | None  # (B, T, 21, 3) [m]
    params: dict[str, FloatArray]  # per hand (T, 2, ...)


def _read_results(file: Path) -> _Results:
    members = load_npz(file)
    is_right = _array(members, "is_right", file, (None, None))
    B, T = is_right.shape
    sides = []
    for b in range(B):
        side = RIGHT if is_right[b].mean() > 0.5 else LEFT
        sides.append(side)
    if len(set(sides)) != len(sides):
        raise InputError(f"{file}: is_right gives two tracks of the same hand ({sides})")
    intrins = _array(members, "intrins", file, (T, 4)) if "intrins" in members else None
    joints_camera = None
    if "joints_camera" in members:
        joints_camera = _array(members, "joints_camera", file, (B, T, N_HAND_LANDMARKS, 3))
    elif "joints" in members:
        joints = _array(members, "joints", file, (B, T, N_HAND_LANDMARKS, 3))
        cam_R = _array(members, "cam_R", file, (B, T, 3, 3))
        cam_t = _array(members, "cam_t", file, (B, T, 3))
        joints_camera = np.einsum("btij,btnj->btni", cam_R, joints) + cam_t[:, :, None, :]
    params: dict[str, FloatArray] = {}
    for key, name, shape in (
        ("pose_body", "mano_pose_body", (N_MANO_POSE,)),
        ("root_orient", "mano_root_orient_world", (3,)),
        ("trans", "mano_trans_world", (3,)),
    ):
        if key in members:
            value = as_float_array(members[key], f"{file}[{key!r}]")
            if value.shape[:2] != (B, T) or int(np.prod(value.shape[2:])) != shape[0]:
                raise InputError(
                    f"{file}[{key!r}] has shape {value.shape}, expected ({B}, {T}, {shape[0]})"
                )
            per_hand = np.full((T, N_HANDS, *shape), np.nan)
            for b, side in enumerate(sides):
                per_hand[:, side] = value[b].reshape(T, *shape)
            params[name] = per_hand
    if "betas" in members:
        betas = _array(members, "betas", file, (B, N_MANO_BETAS))
        per_hand = np.full((T, N_HANDS, N_MANO_BETAS), np.nan)
        for b, side in enumerate(sides):
            per_hand[:, side] = betas[b]
        params["mano_betas"] = per_hand
    return _Results(T, tuple(sides), intrins, joints_camera, params)


class DynHamrObserver(Observer):
    """Reads one Dyn-HaMR sequence (checked on construction)."""

    def __init__(
        self,
        path: str,
        sequence: str | None = None,
        results: str | None = None,
        frames: int | None = None,
        first_frame: int = 0,
        min_conf: float = 0.0,
        fps: float = DEFAULT_FPS,
        focal_px: float | None = None,
        image_size: Sequence[int] | None = None,
        principal_px: Sequence[float] | None = None,
    ) -> None:
        if not (np.isfinite(fps) and fps > 0):
            raise ConfigError(f"observer.fps must be a positive number, got {fps}")
        if frames is not None and frames <= 0:
            raise ConfigError(f"observer.frames must be a positive frame count, got {frames}")
        if not 0 <= min_conf <= 1:
            raise ConfigError(f"observer.min_conf must lie in [0, 1], got {min_conf}")
        self.path = Path(path)
        seq_dir = _sequence_dir(self.path, sequence)
        self.name = seq_dir.name
        tracks = read_tracks(seq_dir, first_frame)
        notes: list[str] = []
        result_file: Path | None
        if results == "none":
            result_file = None
        elif results is not None:
            result_file = Path(results)
            if not result_file.is_file():
                raise InputError(f"observer.results={results!r}: no such file")
        else:
            result_file = find_results(self.path, self.name)
        res = _read_results(result_file) if result_file is not None else None
        last = max(max(t, default=-1) for t in tracks.values()) + 1
        T = frames if frames is not None else res.frames if res is not None else last
        if last > T:
            raise InputError(
                f"{seq_dir}: keypoint files reach frame {last - 1 + first_frame}, beyond the "
                f"{T} frames of " + ("observer.frames" if frames is not None else str(result_file))
            )
        if res is not None and res.frames != T:
            raise InputError(
                f"{result_file} covers {res.frames} frames, but observer.frames={T}; Dyn-HaMR "
                "results must cover the same frames as the keypoints"
            )
        hand_2d = np.full((T, N_HANDS, N_HAND_LANDMARKS, 2), np.nan)
        hand_conf = np.zeros((T, N_HANDS, N_HAND_LANDMARKS))
        for side, per_frame in tracks.items():
            for t, points in per_frame.items():
                hand_2d[t, side] = points[:, :2]
                hand_conf[t, side] = np.where(points[:, 2] >= min_conf, points[:, 2], 0.0)
        seen = hand_conf.max(axis=2) > 0  # (T, H)
        K = self._intrinsics(res, focal_px, principal_px, image_size, result_file)
        assert image_size is not None  # _intrinsics refuses a missing image size
        size = (int(image_size[0]), int(image_size[1]))
        hand_local = local_conf = None
        if res is not None and res.joints_camera is not None:
            hand_local = np.full((T, N_HANDS, N_HAND_LANDMARKS, 3), np.nan)
            for b, side in enumerate(res.side_of_track):
                joints = res.joints_camera[b]
                hand_local[:, side] = joints - joints[:, :1]
            local_conf = (seen & np.all(np.isfinite(hand_local), axis=(2, 3))).astype(np.float64)
        else:
            why = (
                "no world results were found"
                if result_file is None
                else f"{result_file} holds MANO parameters but no 'joints' / 'joints_camera'"
            )
            notes.append(
                f"no wrist-local 3D hands: {why}. Dyn-HaMR's 21 joints need the MANO model, "
                "which is not available here; export them (run_mano) as 'joints' "
                "(B, T, 21, 3) world metres into the results file to use them"
            )
        self._observations = Observations(
            sequence=self.name,
            fps=float(fps),
            image_size=size,
            intrinsics=K,
            valid=seen.any(axis=1),
            sources=("dyn_hamr",),
            hand_2d=hand_2d,
            hand_2d_conf=hand_conf,
            hand_local_3d=hand_local,
            hand_local_conf=local_conf,
            init_params=res.params if res is not None else {},
            notes=tuple(notes),
        )

    @staticmethod
    def _intrinsics(
        res: _Results | None,
        focal_px: float | None,
        principal_px: Sequence[float] | None,
        image_size: Sequence[int] | None,
        result_file: Path | None,
    ) -> FloatArray:
        if image_size is None:
            raise InputError(
                "Dyn-HaMR does not save the image size: set observer.image_size=[width,height]"
            )
        if len(image_size) != 2 or min(image_size) <= 0:
            raise ConfigError(
                f"observer.image_size must be [width, height] in pixels, got {list(image_size)}"
            )
        fx = fy = focal_px
        cx, cy = image_size[0] / 2.0, image_size[1] / 2.0
        if res is not None and res.intrins is not None:
            med = np.median(res.intrins, axis=0)
            if focal_px is None:
                fx, fy = float(med[0]), float(med[1])
            cx, cy = float(med[2]), float(med[3])
        if principal_px is not None:
            cx, cy = float(principal_px[0]), float(principal_px[1])
        if fx is None or fy is None:
            where = f"{result_file} has no 'intrins'" if result_file else "no results file"
            raise InputError(f"{where}: set the focal length with observer.focal_px=<px>")
        if not (fx > 0 and fy > 0):
            raise InputError(f"focal length must be positive, got fx={fx}, fy={fy}")
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    def sequences(self) -> list[str]:
        return [self.name]

    def observe(self, sequence: str) -> Observations:
        if sequence != self.name:
            raise ConfigError(
                f"dyn_hamr observer reads sequence {self.name!r} only, not {sequence!r}"
            )
        return self._observations

    def __repr__(self) -> str:
        obs = self._observations
        return (
            f"DynHamrObserver(path={str(self.path)!r}, sequence={self.name!r}, "
            f"frames={obs.frames}, local_3d={obs.hand_local_3d is not None})"
        )
