"""The ``pose_file`` observer: its config schema, its registration entry, and the observer
that reads every file up front and gives one sequence per file."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from retarget_framework.errors import ConfigError, InputError, choices
from retarget_framework.plugins import ConfigEntry
from retarget_framework.ranges import at_least, greater, ranges
from retarget_framework.safe_load import not_a_file
from retarget_framework.stages.observer import Observer
from retarget_framework.types import Observations
from retarget_plugins.observers.pose_file.observations import (
    observations_from_pose_file,
    turned_upright,
)
from retarget_plugins.observers.pose_file.reader import SUFFIX, read_pose_file
from retarget_plugins.observers.video.geometry import default_intrinsics

__all__ = ["PoseFileObserver", "PoseFileObserverConfig", "config_entries"]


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

    _target_: str = "retarget_plugins.observers.pose_file.observer.PoseFileObserver"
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
