"""The ``sam3d_body`` observer: its config schema, its registration entry, and the observer
that reads and checks one sequence on construction."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from retarget_framework.errors import ConfigError
from retarget_framework.plugins import ConfigEntry
from retarget_framework.ranges import anything, at_least, greater, ranges
from retarget_framework.stages.observer import Observer
from retarget_framework.types import FloatArray, Observations
from retarget_plugins.observers.mhr70 import body_from_mhr70, hands_from_mhr70
from retarget_plugins.observers.sam3d_body.camera import camera_points, resolve_camera
from retarget_plugins.observers.sam3d_body.keypoints import keypoint_observations
from retarget_plugins.observers.sam3d_body.reader import (
    DEFAULT_FPS,
    N_JOINTS,
    OPTIONAL_KEYS,
    PARAM_KEYS,
    read_person_frames,
    sequence_name,
)

__all__ = ["Sam3dBodyConfig", "Sam3dBodyObserver", "config_entries"]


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

    _target_: str = "retarget_plugins.observers.sam3d_body.observer.Sam3dBodyObserver"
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
