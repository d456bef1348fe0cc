"""Reading one person's per-frame SAM 3D Body dicts from a directory (either on-disk
layout), checked, as :class:`PersonFrames`."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.safe_load import load_npz
from retarget_framework.types import FloatArray
from retarget_plugins.observers.mhr70 import N_MHR70

__all__ = ["PersonFrames", "read_person_frames", "sequence_name"]

DEFAULT_FPS = 30.0  # [frames/s] the files carry no frame rate
N_JOINTS = 127  # MHR skeleton joints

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


def sequence_name(path: Path, sequence: str | None) -> str:
    """``sequence`` if given, else the directory's name (its parent's for ``mhr_params/``)."""
    if sequence:
        return sequence
    path = path.resolve()
    return path.parent.name if path.name == BODY4D_SUBDIR else path.name
