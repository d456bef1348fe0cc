"""The ``sam_body4d`` observer: SAM-Body4D's video-level MHR70 keypoints and frame validity.

SAM-Body4D (gaomingqi/sam-body4d, ``scripts/offline_app_*_kp.py``) writes
``OUTPUT_DIR/mhr_params/<frame>_data.npz`` (member ``data``: the pickled list of
per-person SAM 3D Body dicts after its temporal smoothing, ``None`` for a frame where the
tracked mask is empty) and, in some versions, ``<frame>_id.npz`` (member ``data``: the SAM3
object ids). Reading the pickles needs ``observer.allow_pickle=true`` (a restricted
unpickler: :mod:`retarget_framework.safe_load`).

This source contributes what the paper takes from SAM-Body4D: image-space MHR70 keypoints
(``body_2d``, ``hand_2d``; confidence 1, the model gives none) and frame validity. A frame
is valid when the followed person is in it (not ``None``, id present) and, when
``observer.validity`` names a file, that file's flag is 1. SAM-Body4D does not save its
per-object occlusion flags (``occ_dict``: 1 = unoccluded); dump them yourself as

- ``.json``: a list of 0/1 per frame, or ``{"<obj id>": [0/1, ...], ...}`` (``occ_dict``);
- ``.npz`` / ``.npy``: an array ``valid`` (T,) of 0/1, or one array per object id.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from retarget_framework.errors import ConfigError, InputError, choices
from retarget_framework.plugins import ConfigEntry
from retarget_framework.safe_load import load_npz
from retarget_framework.stages.observer import Observer
from retarget_framework.types import BoolArray, Observations
from retarget_plugins.observers.sam3d_body.camera import resolve_camera
from retarget_plugins.observers.sam3d_body.keypoints import keypoint_observations
from retarget_plugins.observers.sam3d_body.observer import Sam3dBodyConfig
from retarget_plugins.observers.sam3d_body.reader import (
    DEFAULT_FPS,
    PersonFrames,
    read_person_frames,
    sequence_name,
)

__all__ = ["SamBody4dConfig", "SamBody4dObserver", "config_entries", "read_validity"]

VALIDITY_KEY = "valid"
VALIDITY_SUFFIXES = (".json", ".npz", ".npy")


@dataclass
class SamBody4dConfig(Sam3dBodyConfig):
    """Schema of ``observer=sam_body4d``: ``observer=sam3d_body``'s options (and their
    ranges), and a validity file.

    Attributes:
        validity: optional per-frame validity file (module docstring), e.g. an ``occ_dict``
            dump. ``person_id`` also picks the object's flags in a per-object file.
    """

    _target_: str = "retarget_plugins.observers.sam_body4d.SamBody4dObserver"
    validity: str | None = None


def config_entries() -> list[ConfigEntry]:
    """This module's entries for the observers' registration hook."""
    return [
        ConfigEntry(
            group="observer",
            name="sam_body4d",
            node=SamBody4dConfig,
            description="saved SAM-Body4D outputs (mhr_params/<frame>_data.npz): video-level "
            "MHR70 2D keypoints and frame validity",
        )
    ]


def _flags(value: object, where: str, frames: int) -> BoolArray:
    try:
        flags = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where} must be a list of 0/1 flags: {exc}") from exc
    if flags.shape[0] != frames:
        raise InputError(
            f"{where} has {flags.shape[0]} flags, but the sequence has {frames} frames"
        )
    if not np.all(np.isin(flags, (0.0, 1.0))):
        raise InputError(f"{where} must hold only 0 and 1 (1 = valid)")
    return flags.astype(bool)


def read_validity(path: str | Path, frames: int, person_id: int | None) -> BoolArray:
    """(T,) validity flags from an exported file (formats in the module docstring).

    Raises:
        InputError: unreadable file, wrong length, values other than 0/1, or a per-object
            file without ``person_id`` (when it holds several objects) or without that id.
    """
    source = Path(path)
    if source.suffix not in VALIDITY_SUFFIXES:
        raise InputError(
            f"observer.validity={str(source)!r}: unknown format; valid suffixes: "
            f"{choices(VALIDITY_SUFFIXES)}"
        )
    if not source.is_file():
        raise InputError(f"observer.validity={str(source)!r}: no such file")
    table: dict[str, object]
    if source.suffix == ".json":
        try:
            content = json.loads(source.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"{source}: not valid JSON ({exc})") from exc
        if isinstance(content, list):
            return _flags(content, str(source), frames)
        if not isinstance(content, dict):
            raise InputError(f"{source}: expected a list of flags or {{obj_id: flags}}")
        table = {str(k): v for k, v in content.items()}
    elif source.suffix == ".npy":
        try:
            return _flags(np.load(source, allow_pickle=False), str(source), frames)
        except ValueError as exc:
            raise InputError(f"{source}: not a plain .npy array ({exc})") from exc
    else:
        table = dict(load_npz(source))
    if VALIDITY_KEY in table:
        return _flags(table[VALIDITY_KEY], f"{source}[{VALIDITY_KEY!r}]", frames)
    if person_id is not None:
        if str(person_id) not in table:
            raise InputError(
                f"{source}: no flags for object id {person_id}; it has {choices(table)}"
            )
        return _flags(table[str(person_id)], f"{source}[{str(person_id)!r}]", frames)
    if len(table) == 1:
        ((key, value),) = table.items()
        return _flags(value, f"{source}[{key!r}]", frames)
    raise InputError(
        f"{source} holds flags for objects {choices(table)}; choose one with "
        "observer.person_id=<id>"
    )


class SamBody4dObserver(Observer):
    """Reads one SAM-Body4D sequence's 2D keypoints and validity (checked on construction)."""

    def __init__(
        self,
        path: str,
        validity: str | None = None,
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
        self.frames: PersonFrames = read_person_frames(
            self.path, allow_pickle=allow_pickle, person_id=person_id, person_index=person_index
        )
        K, size, notes = resolve_camera(
            self.frames, focal_px=focal_px, image_size=image_size, principal_px=principal_px
        )
        valid = self.frames.valid
        if validity is not None:
            flags = read_validity(validity, self.frames.frames, person_id)
            dropped = int((valid & ~flags).sum())
            if dropped:
                notes.append(f"{dropped} frame(s) marked invalid by {validity}")
            valid = valid & flags
            if not valid.any():
                raise InputError(
                    f"{validity}: every frame with the person is flagged invalid; nothing to "
                    "retarget"
                )
        kp = keypoint_observations(self.frames, K)
        # Frames a validity file rejects keep their keypoints but lose their confidence.
        kp.body_2d_conf[~valid] = 0.0
        kp.hand_2d_conf[~valid] = 0.0
        self.name = sequence_name(self.path, sequence)
        self._observations = Observations(
            sequence=self.name,
            fps=float(fps),
            image_size=size,
            intrinsics=K,
            valid=valid,
            sources=("sam_body4d",),
            body_2d=kp.body_2d,
            body_2d_conf=kp.body_2d_conf,
            hand_2d=kp.hand_2d,
            hand_2d_conf=kp.hand_2d_conf,
            notes=(*self.frames.notes, *notes, *kp.notes),
        )

    def sequences(self) -> list[str]:
        return [self.name]

    def observe(self, sequence: str) -> Observations:
        if sequence != self.name:
            raise ConfigError(
                f"sam_body4d observer reads sequence {self.name!r} only, not {sequence!r}"
            )
        return self._observations

    def __repr__(self) -> str:
        return (
            f"SamBody4dObserver(path={str(self.path)!r}, frames={self.frames.frames}, "
            f"valid={int(self._observations.valid.sum())})"
        )
