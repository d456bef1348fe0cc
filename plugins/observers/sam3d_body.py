"""The ``sam3d_body`` observer: frame-wise SAM 3D Body outputs saved to disk.

SAM 3D Body returns one dict per detected person (``reference/formats.md`` §2). Two
on-disk layouts are read, frame order = the frame number in the file name:

- one ``.npz`` per frame holding one person's dict as its members (``np.savez(f, **d)``,
  as the MHR repository's samples are saved);
- the SAM-Body4D layout: ``[mhr_params/]<frame>_data.npz`` whose one member ``data`` is
  the pickled list of per-person dicts (``None`` for a frame with nobody), optionally
  with ``<frame>_id.npz`` holding the SAM3 object ids. Reading it needs
  ``observer.allow_pickle=true`` (see :mod:`retarget_framework.safe_load`).

Units and frames: ``pred_keypoints_3d`` and ``pred_joint_coords`` are metres in OpenCV
camera axes *without* the translation; adding ``pred_cam_t`` gives camera coordinates
(SAM 3D Body already flipped MHR's Y-up, Z-forward-of-the-body frame by diag(1, -1, -1)).
``pred_keypoints_2d`` are full-image pixels, the projection of those points with
``focal_length`` and the principal point at the image centre.

The observations: ``body_2d``/``hand_2d`` (MHR70 → project layouts, confidence 1: the
model gives none), ``init_body_3d``/``init_hand_3d`` in camera coordinates, and
``init_params`` with the SAM 3D Body keys verbatim (``mhr_model_params`` (T, 204),
``shape_params``, ``scale_params``, ``body_pose_params``, ``hand_pose_params``,
``global_rot``, ``expr_params``) plus ``cam_t`` (T, 3) [m], ``joint_coords_camera``
(T, 127, 3) [m] and ``focal_length`` (T,) [px] when present. Frames without the person
are invalid, with NaN coordinates and zero confidence.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.geometry import project
from retarget_framework.plugins import ConfigEntry
from retarget_framework.ranges import anything, at_least, greater, ranges
from retarget_framework.safe_load import load_npz
from retarget_framework.stages.observer import Observer
from retarget_framework.types import (
    N_BODY,
    N_HAND_LANDMARKS,
    N_HANDS,
    FloatArray,
    Observations,
)
from retarget_plugins.observers.mhr70 import N_MHR70, body_from_mhr70, hands_from_mhr70

__all__ = [
    "Keypoints2d",
    "PersonFrames",
    "Sam3dBodyConfig",
    "Sam3dBodyObserver",
    "config_entries",
    "fit_pinhole",
    "keypoint_observations",
    "read_person_frames",
    "reprojection_error_px",
    "resolve_camera",
    "sequence_name",
]

DEFAULT_FPS = 30.0  # [frames/s] the files carry no frame rate
N_JOINTS = 127  # MHR skeleton joints
REPROJECTION_NOTE_PX = 2.0  # median |projected kp3d - pred_keypoints_2d| worth a note [px]
FOCAL_SPREAD_NOTE = 1e-3  # relative per-frame focal spread worth a note

# key -> shape of one person's value; the first three are what every use needs.
REQUIRED_KEYS: dict[str, tuple[int, ...]] = {
    "pred_keypoints_3d": (N_MHR70, 3),
    "pred_keypoints_2d": (N_MHR70, 2),
    "pred_cam_t": (3,),
}
OPTIONAL_KEYS: dict[str, tuple[int, ...]] = {
    "focal_length": (),
    "pred_joint_coords": (N_JOINTS, 3),
    "mhr_model_params": (204,),
    "shape_params": (45,),
    "scale_params": (28,),
    "body_pose_params": (133,),
    "hand_pose_params": (108,),
    "global_rot": (3,),
    "expr_params": (72,),
}
PARAM_KEYS = (
    "mhr_model_params",
    "shape_params",
    "scale_params",
    "body_pose_params",
    "hand_pose_params",
    "global_rot",
    "expr_params",
)
DATA_SUFFIX = "_data"  # SAM-Body4D: <frame>_data.npz holds the per-person list
ID_SUFFIX = "_id"  # SAM-Body4D: <frame>_id.npz holds the object ids
BODY4D_SUBDIR = "mhr_params"
_TRAILING_INT = re.compile(r"(\d+)$")


@ranges(
    fps=greater(0.0, "[frames/s]"),
    focal_px=greater(0.0, "[px]"),
    person_id=anything("a track id as written by the tool"),
    person_index=at_least(0, "an index into each frame's people"),
)
@dataclass
class Sam3dBodyConfig:
    """Schema of ``observer=sam3d_body``.

    Attributes:
        path: directory of per-frame outputs (either layout of the module docstring).
        sequence: name of the sequence; default the directory's name.
        fps: frame rate of the video [frames/s] (the files do not store it).
        focal_px: focal length [px]; default the files' ``focal_length``. Required when
            the files lack it (the MHR samples do).
        image_size: ``[width, height]`` [px]; default from a saved ``mask``. Required
            when the files hold no mask.
        principal_px: ``[cx, cy]`` [px]; default the image centre, as SAM 3D Body uses.
        person_id: SAM3 object id to follow (needs ``<frame>_id.npz`` files).
        person_index: position in each frame's person list to follow. With neither,
            every frame must hold at most one person.
        allow_pickle: decode object arrays (the SAM-Body4D layout) with the restricted
            unpickler; off by default, so such files are refused.
    """

    _target_: str = "retarget_plugins.observers.sam3d_body.Sam3dBodyObserver"
    path: str = "???"
    sequence: str | None = None
    fps: float = DEFAULT_FPS
    focal_px: float | None = None
    image_size: list[int] | None = None
    principal_px: list[float] | None = None
    person_id: int | None = None
    person_index: int | None = None
    allow_pickle: bool = False


def config_entries() -> list[ConfigEntry]:
    """This module's entries for the observers' registration hook."""
    return [
        ConfigEntry(
            group="observer",
            name="sam3d_body",
            node=Sam3dBodyConfig,
            description="saved SAM 3D Body outputs (per-frame npz): frame-wise MHR "
            "initialisation and MHR70 2D keypoints",
        )
    ]


@dataclass(frozen=True)
class PersonFrames:
    """One person's per-frame SAM 3D Body dicts, read and validated.

    Attributes:
        directory: where the frames were read from.
        files: (T,) the file of each frame (``None`` for a frame number with no file).
        persons: (T,) the selected person's dict (arrays as float64), ``None`` if absent.
        image_size: (width, height) from a saved mask, if any.
        notes: what the reader wants the report to say.
    """

    directory: Path
    files: tuple[Path | None, ...]
    persons: tuple[Mapping[str, FloatArray] | None, ...]
    image_size: tuple[int, int] | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def frames(self) -> int:
        return len(self.persons)

    @property
    def valid(self) -> np.ndarray:
        """(T,) bool: the person was found in the frame."""
        return np.array([p is not None for p in self.persons], dtype=bool)

    def stack(self, key: str, shape: tuple[int, ...]) -> FloatArray | None:
        """(T, *shape) values of ``key``, NaN on invalid frames; None if a valid frame lacks it."""
        out = np.full((self.frames, *shape), np.nan)
        for t, person in enumerate(self.persons):
            if person is None:
                continue
            if key not in person:
                return None
            out[t] = person[key]
        return out


def _frame_number(stem: str) -> int | None:
    m = _TRAILING_INT.search(stem)
    return int(m.group(1)) if m else None


def _natural_key(path: Path) -> tuple[Any, ...]:
    return tuple(int(s) if s.isdigit() else s for s in re.split(r"(\d+)", path.name))


def _frame_files(directory: Path) -> tuple[list[Path], bool]:
    """The per-frame files in frame order, and whether they use the SAM-Body4D naming."""
    if not directory.is_dir():
        raise InputError(f"observer.path={str(directory)!r} is not a directory")
    search = directory
    if not any(directory.glob(f"*{DATA_SUFFIX}.npz")) and (directory / BODY4D_SUBDIR).is_dir():
        search = directory / BODY4D_SUBDIR
    data = sorted(search.glob(f"*{DATA_SUFFIX}.npz"), key=_natural_key)
    if data:
        return data, True
    plain = sorted(
        (p for p in search.glob("*.npz") if not p.stem.endswith(ID_SUFFIX)), key=_natural_key
    )
    if not plain:
        raise InputError(
            f"{directory}: no SAM 3D Body outputs found; expected one .npz per frame "
            f"(np.savez(f, **person_dict)) or SAM-Body4D's {BODY4D_SUBDIR}/<frame>"
            f"{DATA_SUFFIX}.npz"
        )
    return plain, False


def _frame_slots(files: Sequence[Path], body4d: bool) -> tuple[list[Path | None], list[str]]:
    """Place files at their frame numbers (gaps → None); file order when unnumbered."""
    stems = [f.stem[: -len(DATA_SUFFIX)] if body4d else f.stem for f in files]
    numbers = [_frame_number(s) for s in stems]
    if any(n is None for n in numbers) or len(set(numbers)) != len(numbers):
        return list(files), []
    ints = [n for n in numbers if n is not None]
    first = min(ints)
    slots: list[Path | None] = [None] * (max(ints) - first + 1)
    for n, f in zip(ints, files, strict=True):
        slots[n - first] = f
    missing = [str(i + first) for i, s in enumerate(slots) if s is None]
    notes = []
    if missing:
        shown = ", ".join(missing[:10]) + (" ..." if len(missing) > 10 else "")
        notes.append(f"{len(missing)} frame number(s) have no file and are invalid: {shown}")
    return slots, notes


def _as_array(value: Any, where: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where} is not numeric: {exc}") from exc


def _validate_person(raw: Mapping[str, Any], where: str) -> dict[str, FloatArray]:
    """Check one person's dict; return its known keys as float64 arrays."""
    if not isinstance(raw, Mapping):
        raise InputError(f"{where}: expected a per-person dict, found {type(raw).__name__}")
    missing = [k for k in REQUIRED_KEYS if k not in raw]
    if missing:
        raise InputError(
            f"{where}: missing key(s) {missing} of a SAM 3D Body person dict; it has "
            f"{sorted(raw)}; required: {sorted(REQUIRED_KEYS)}"
        )
    person: dict[str, FloatArray] = {}
    for key, shape in {**REQUIRED_KEYS, **OPTIONAL_KEYS}.items():
        if key not in raw or raw[key] is None:
            continue
        value = _as_array(raw[key], f"{where}[{key!r}]")
        if key == "focal_length" and value.size == 1:
            value = value.reshape(())
        if value.shape != shape:
            raise InputError(
                f"{where}[{key!r}] has shape {value.shape}, expected {shape}"
                + (f" (MHR70 has {N_MHR70} keypoints)" if "keypoints" in key else "")
            )
        if not np.all(np.isfinite(value)):
            raise InputError(f"{where}[{key!r}] contains NaN or inf")
        person[key] = value
    if person["pred_cam_t"][2] <= 0 or np.any(
        person["pred_keypoints_3d"][:, 2] + person["pred_cam_t"][2] <= 0
    ):
        raise InputError(f"{where}: keypoints lie behind the camera (pred_cam_t z <= 0)")
    if "focal_length" in person and person["focal_length"] <= 0:
        raise InputError(f"{where}['focal_length'] must be positive, got {person['focal_length']}")
    return person


def _mask_size(raw: Mapping[str, Any]) -> tuple[int, int] | None:
    mask = raw.get("mask")
    if isinstance(mask, np.ndarray) and mask.ndim >= 2:
        return int(mask.shape[1]), int(mask.shape[0])
    return None


def _select(
    entries: list[Any],
    ids: list[int] | None,
    where: str,
    person_id: int | None,
    person_index: int | None,
) -> Any | None:
    """The followed person's raw dict in one frame's person list, or None if absent."""
    if person_id is not None:
        if ids is None:
            raise InputError(
                f"{where}: observer.person_id={person_id} needs the object ids of "
                f"<frame>{ID_SUFFIX}.npz, which are not there; use observer.person_index"
            )
        if len(ids) != len(entries):
            raise InputError(f"{where}: {len(entries)} person(s) but {len(ids)} id(s)")
        return entries[ids.index(person_id)] if person_id in ids else None
    if person_index is not None:
        return entries[person_index] if person_index < len(entries) else None
    if len(entries) > 1:
        hint = f" (object ids {ids})" if ids is not None else ""
        raise InputError(
            f"{where}: {len(entries)} people in this frame{hint}; choose one with "
            "observer.person_id=<SAM3 object id> or observer.person_index=<position>"
        )
    return entries[0] if entries else None


def _read_ids(data_file: Path, allow_pickle: bool) -> list[int] | None:
    id_file = data_file.with_name(data_file.name.replace(f"{DATA_SUFFIX}.npz", f"{ID_SUFFIX}.npz"))
    if not id_file.is_file():
        return None
    members = load_npz(id_file, allow_pickle=allow_pickle, option="observer.allow_pickle")
    if "data" not in members:
        raise InputError(
            f"{id_file}: missing key 'data' (the object ids); it has {sorted(members)}"
        )
    value = members["data"]
    if value is None:
        return []
    try:
        return [int(v) for v in np.asarray(value).reshape(-1)]
    except (TypeError, ValueError) as exc:
        raise InputError(f"{id_file}['data'] must hold integer object ids: {exc}") from exc


def read_person_frames(
    path: str | Path,
    *,
    allow_pickle: bool = False,
    person_id: int | None = None,
    person_index: int | None = None,
) -> PersonFrames:
    """Read and validate one person's per-frame SAM 3D Body dicts from a directory.

    Raises:
        InputError: naming the file and what is wrong: no files, a refused pickle, a
            missing key, a wrong shape, NaNs, several people with no selection, or no
            frame with the person.
    """
    if person_index is not None and person_index < 0:
        raise ConfigError(f"observer.person_index must be >= 0, got {person_index}")
    directory = Path(path)
    files, body4d = _frame_files(directory)
    slots, notes = _frame_slots(files, body4d)
    persons: list[dict[str, FloatArray] | None] = []
    sizes: set[tuple[int, int]] = set()
    for f in slots:
        if f is None:
            persons.append(None)
            continue
        members = load_npz(f, allow_pickle=allow_pickle, option="observer.allow_pickle")
        if body4d or set(members) == {"data"}:
            if "data" not in members:
                raise InputError(
                    f"{f}: missing key 'data' (the list of per-person dicts); it has "
                    f"{sorted(members)}"
                )
            data = members["data"]
            entries = [] if data is None else list(data) if isinstance(data, list) else [data]
            ids = _read_ids(f, allow_pickle) if body4d else None
        else:
            entries, ids = [members], None
        raw = _select(entries, ids, str(f), person_id, person_index)
        if raw is None:
            persons.append(None)
            continue
        persons.append(_validate_person(raw, str(f)))
        size = _mask_size(raw)
        if size is not None:
            sizes.add(size)
    if not any(p is not None for p in persons):
        who = (
            f"person_id={person_id}"
            if person_id is not None
            else f"person_index={person_index}"
            if person_index is not None
            else "a person"
        )
        raise InputError(f"{directory}: no frame among {len(files)} file(s) holds {who}")
    if len(sizes) > 1:
        raise InputError(f"{directory}: the saved masks have different sizes {sorted(sizes)}")
    return PersonFrames(
        directory=directory,
        files=tuple(slots),
        persons=tuple(persons),
        image_size=next(iter(sizes)) if sizes else None,
        notes=tuple(notes),
    )


def fit_pinhole(points_camera: FloatArray, pixels: FloatArray) -> tuple[float, float, float]:
    """Least-squares (f, cx, cy) [px] of ``u = f·x/z + cx, v = f·y/z + cy`` (fx = fy).

    Args:
        points_camera: (N, 3) camera points [m], z > 0.
        pixels: (N, 2) their image positions [px].
    """
    xy = points_camera[:, :2] / points_camera[:, 2:3]
    N = xy.shape[0]
    A = np.zeros((2 * N, 3))
    A[:N, 0], A[:N, 1] = xy[:, 0], 1.0
    A[N:, 0], A[N:, 2] = xy[:, 1], 1.0
    (f, cx, cy), *_ = np.linalg.lstsq(A, np.concatenate([pixels[:, 0], pixels[:, 1]]), rcond=None)
    return float(f), float(cx), float(cy)


def camera_points(frames: PersonFrames, key: str = "pred_keypoints_3d") -> FloatArray:
    """(T, N, 3) ``key`` + ``pred_cam_t`` in camera coordinates [m]; NaN on invalid frames."""
    n = REQUIRED_KEYS.get(key, OPTIONAL_KEYS.get(key))
    assert n is not None
    points = frames.stack(key, n)
    cam_t = frames.stack("pred_cam_t", (3,))
    if points is None or cam_t is None:
        raise InputError(f"{frames.directory}: some valid frames lack {key!r}")
    return points + cam_t[:, None, :]


def resolve_camera(
    frames: PersonFrames,
    *,
    focal_px: float | None,
    image_size: Sequence[int] | None,
    principal_px: Sequence[float] | None,
) -> tuple[FloatArray, tuple[int, int], list[str]]:
    """Intrinsics (3, 3) and image size (w, h) from the config, else the files.

    Raises:
        InputError: neither gives the focal length or the image size; the message gives
            the values the files' own 2D/3D keypoints imply.
    """
    notes: list[str] = []
    if image_size is not None:
        if len(image_size) != 2 or min(image_size) <= 0:
            raise ConfigError(
                f"observer.image_size must be [width, height] in pixels, got {list(image_size)}"
            )
        size = (int(image_size[0]), int(image_size[1]))
    elif frames.image_size is not None:
        size = frames.image_size
    else:
        size = None
    focals = frames.stack("focal_length", ())
    if focal_px is not None:
        if not (np.isfinite(focal_px) and focal_px > 0):
            raise ConfigError(f"observer.focal_px must be a positive number, got {focal_px}")
        focal = float(focal_px)
    elif focals is not None:
        f_valid = focals[frames.valid]
        focal = float(np.median(f_valid))
        if np.ptp(f_valid) > FOCAL_SPREAD_NOTE * focal:
            notes.append(
                f"focal_length varies over frames ({f_valid.min():.1f}-{f_valid.max():.1f} px); "
                f"using the median {focal:.1f} px"
            )
    else:
        focal = None
    if focal is None or size is None:
        valid = frames.valid
        points = camera_points(frames)[valid].reshape(-1, 3)
        pixels = frames.stack("pred_keypoints_2d", (N_MHR70, 2))
        assert pixels is not None
        f_fit, cx, cy = fit_pinhole(points, pixels[valid].reshape(-1, 2))
        lacking = [
            name
            for name, value in (("observer.focal_px", focal), ("observer.image_size", size))
            if value is None
        ]
        raise InputError(
            f"{frames.directory}: the files store no "
            + " and no ".join(
                {"observer.focal_px": "focal_length", "observer.image_size": "mask (image size)"}[n]
                for n in lacking
            )
            + f"; set {' and '.join(lacking)}. The files' own 2D and 3D keypoints imply "
            f"focal ≈ {f_fit:.2f} px and principal point ≈ ({cx:.1f}, {cy:.1f}) px, i.e. "
            f"image_size=[{round(2 * cx)},{round(2 * cy)}] if it is the image centre"
        )
    if principal_px is not None:
        if len(principal_px) != 2:
            raise ConfigError(f"observer.principal_px must be [cx, cy], got {list(principal_px)}")
        cx, cy = float(principal_px[0]), float(principal_px[1])
    else:
        cx, cy = size[0] / 2.0, size[1] / 2.0
    K = np.array([[focal, 0.0, cx], [0.0, focal, cy], [0.0, 0.0, 1.0]])
    return K, size, notes


def reprojection_error_px(frames: PersonFrames, K: FloatArray) -> FloatArray:
    """(T, 70) |project(kp3d + cam_t) - pred_keypoints_2d| [px]; NaN on invalid frames."""
    pixels = frames.stack("pred_keypoints_2d", (N_MHR70, 2))
    assert pixels is not None
    return np.linalg.norm(project(camera_points(frames), K) - pixels, axis=-1)


class Keypoints2d(NamedTuple):
    """MHR70 image keypoints in the project's layouts (fields of :class:`Observations`)."""

    body_2d: FloatArray  # (T, K, 2) [px]
    body_2d_conf: FloatArray  # (T, K)
    hand_2d: FloatArray  # (T, H, 21, 2) [px]
    hand_2d_conf: FloatArray  # (T, H, 21)
    notes: list[str]


def keypoint_observations(frames: PersonFrames, K: FloatArray) -> Keypoints2d:
    """MHR70 2D keypoints mapped to the body and hand layouts; confidence 1 on valid frames
    (SAM 3D Body gives none), 0 elsewhere. A note flags keypoints that disagree with the
    projection of the 3D ones through ``K`` (a wrong focal length or image size)."""
    valid = frames.valid
    T = frames.frames
    pixels = frames.stack("pred_keypoints_2d", (N_MHR70, 2))
    assert pixels is not None
    conf = valid.astype(np.float64)
    notes: list[str] = []
    median = float(np.median(reprojection_error_px(frames, K)[valid]))
    if median > REPROJECTION_NOTE_PX:
        notes.append(
            f"pred_keypoints_2d differ from the projection of pred_keypoints_3d + pred_cam_t "
            f"by {median:.1f} px (median): the focal length or image size may be wrong"
        )
    return Keypoints2d(
        body_2d=body_from_mhr70(pixels),
        body_2d_conf=np.broadcast_to(conf[:, None], (T, N_BODY)).copy(),
        hand_2d=hands_from_mhr70(pixels),
        hand_2d_conf=np.broadcast_to(conf[:, None, None], (T, N_HANDS, N_HAND_LANDMARKS)).copy(),
        notes=notes,
    )


def sequence_name(path: Path, sequence: str | None) -> str:
    """``sequence`` if given, else the directory's name (its parent's for ``mhr_params/``)."""
    if sequence:
        return sequence
    path = path.resolve()
    return path.parent.name if path.name == BODY4D_SUBDIR else path.name


class Sam3dBodyObserver(Observer):
    """Reads one sequence of saved SAM 3D Body outputs; everything is checked on construction,
    so a bad file fails the run before any output is written."""

    def __init__(
        self,
        path: str,
        sequence: str | None = None,
        fps: float = DEFAULT_FPS,
        focal_px: float | None = None,
        image_size: Sequence[int] | None = None,
        principal_px: Sequence[float] | None = None,
        person_id: int | None = None,
        person_index: int | None = None,
        allow_pickle: bool = False,
    ) -> None:
        if not (np.isfinite(fps) and fps > 0):
            raise ConfigError(f"observer.fps must be a positive number, got {fps}")
        self.path = Path(path)
        self.frames = read_person_frames(
            self.path, allow_pickle=allow_pickle, person_id=person_id, person_index=person_index
        )
        K, size, cam_notes = resolve_camera(
            self.frames, focal_px=focal_px, image_size=image_size, principal_px=principal_px
        )
        self.name = sequence_name(self.path, sequence)
        self._observations = self._build(float(fps), K, size, cam_notes)

    def _build(
        self, fps: float, K: FloatArray, size: tuple[int, int], notes: list[str]
    ) -> Observations:
        frames = self.frames
        kp = keypoint_observations(frames, K)
        kp3d = camera_points(frames)
        init_params: dict[str, FloatArray] = {}
        for key in PARAM_KEYS:
            value = frames.stack(key, OPTIONAL_KEYS[key])
            if value is not None:
                init_params[key] = value
        cam_t = frames.stack("pred_cam_t", (3,))
        assert cam_t is not None
        init_params["cam_t"] = cam_t
        if frames.stack("pred_joint_coords", (N_JOINTS, 3)) is not None:
            init_params["joint_coords_camera"] = camera_points(frames, "pred_joint_coords")
        focals = frames.stack("focal_length", ())
        if focals is not None:
            init_params["focal_length"] = focals
        return Observations(
            sequence=self.name,
            fps=fps,
            image_size=size,
            intrinsics=K,
            valid=frames.valid,
            sources=("sam3d_body",),
            body_2d=kp.body_2d,
            body_2d_conf=kp.body_2d_conf,
            hand_2d=kp.hand_2d,
            hand_2d_conf=kp.hand_2d_conf,
            init_body_3d=body_from_mhr70(kp3d),
            init_hand_3d=hands_from_mhr70(kp3d),
            init_params=init_params,
            notes=(*frames.notes, *notes, *kp.notes),
        )

    def sequences(self) -> list[str]:
        return [self.name]

    def observe(self, sequence: str) -> Observations:
        if sequence != self.name:
            raise ConfigError(
                f"sam3d_body observer reads sequence {self.name!r} only, not {sequence!r}"
            )
        return self._observations

    def __repr__(self) -> str:
        return (
            f"Sam3dBodyObserver(path={str(self.path)!r}, frames={self.frames.frames}, "
            f"valid={int(self.frames.valid.sum())})"
        )
