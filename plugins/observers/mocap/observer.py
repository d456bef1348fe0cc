"""The ``mocap`` observer: 3D joint sequences (``.npy``/``.npz`` arrays, BVH) as input,
with the truth they carry.

Two modes (``observer.camera``):

- ``none``: the mocap *is* the reconstruction and the truth. The observations carry the
  exact 3D body and hands (in the coordinates of the virtual camera, which only places
  them) and their exact projections; with ``reconstruction=framewise repair=none`` the
  motion is retargeted as it is and ``truth.*`` measures the retargeting alone. (An
  observer preset cannot choose another group's option in Hydra, so the default
  reconstruction fits the human model to these exact observations unless told so.)
- ``virtual``: the mocap is filmed by the pinhole camera of :mod:`.camera` and corrupted
  by the demo's perception model (``observer.perception=exact|realistic``) into camera
  observations, so any mocap file is a ground-truth benchmark of the monocular pipeline
  (the preset ``observer=mocap_virtual``).
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from retarget_framework.errors import ConfigError, choices
from retarget_framework.geometry import project
from retarget_framework.plugins import ConfigEntry
from retarget_framework.ranges import anything, greater, ranges
from retarget_framework.stages.observer import Observer
from retarget_framework.temporal import canonical_hands
from retarget_framework.types import (
    BODY_KEYPOINTS,
    N_HANDS,
    FloatArray,
    GroundTruth,
    HumanMotion,
    Observations,
)
from retarget_plugins.observers.demo import PERCEPTION_MODELS, in_image
from retarget_plugins.observers.demo.perception import simulate
from retarget_plugins.observers.mocap.camera import VirtualCamera
from retarget_plugins.observers.mocap.layouts import LAYOUT_NAMES, landmarks
from retarget_plugins.observers.mocap.normalise import UNITS, UP_AXES, to_person_frame
from retarget_plugins.observers.mocap.readers import read_motion

CAMERA_MODES = ("none", "virtual")
_K = {name: i for i, name in enumerate(BODY_KEYPOINTS)}
_ARMS = [_K[f"{s}_{j}"] for j in ("shoulder", "elbow", "wrist") for s in ("left", "right")]


@ranges(
    fps=greater(0.0, "[frames/s]; required for .npy/.npz files that do not store it"),
    seed=anything("any integer seed"),
)
@dataclass
class MocapObserverConfig:
    """Schema of ``observer=mocap``.

    Attributes:
        path: the motion file (``.npy``, ``.npz`` or ``.bvh``).
        layout: the joint layout (:data:`~.layouts.LAYOUT_NAMES`); None = inferred from
            the file (its joint count, an npz ``layout`` key, or BVH).
        units: the file's length unit: ``m``, ``cm`` or ``mm``.
        up: the file's up axis: ``x``, ``y``, ``z``, ``-x``, ``-y`` or ``-z``.
        fps: frame rate [frames/s]; None = the file's (npz ``fps``/``mocap_framerate``,
            BVH ``Frame Time``). Given, it wins over the file's.
        camera: ``none`` (3D retargeted directly) or ``virtual`` (filmed, observed).
        virtual: the virtual camera (:class:`~.camera.VirtualCamera`).
        perception: ``exact`` or ``realistic`` (the demo's model); ``camera=virtual`` only.
        seed: seeds the perception noise (per sequence).
    """

    _target_: str = "retarget_plugins.observers.mocap.observer.MocapObserver"
    path: str = "???"
    layout: str | None = None
    units: str = "m"
    up: str = "y"
    fps: float | None = None
    camera: str = "none"
    virtual: VirtualCamera = field(default_factory=VirtualCamera)
    perception: str = "exact"
    seed: int = 0


@dataclass
class MocapVirtualConfig(MocapObserverConfig):
    """Schema of ``observer=mocap_virtual``: ``observer=mocap`` filmed by the virtual
    camera through the realistic perception model."""

    camera: str = "virtual"
    perception: str = "realistic"


def config_entries() -> list[ConfigEntry]:
    """This package's entries for the observers' registration hook."""
    return [
        ConfigEntry(
            group="observer",
            name="mocap",
            node=MocapObserverConfig,
            description="3D joint sequences (.npy/.npz in SMPL-X, SMPL-H, MANO or MediaPipe "
            "layouts; BVH) with their truth, retargeted directly (camera=none) or filmed by a "
            "virtual camera (camera=virtual)",
        ),
        ConfigEntry(
            group="observer",
            name="mocap_virtual",
            node=MocapVirtualConfig,
            description="a mocap file filmed by the virtual camera through the demo's realistic "
            "perception: a ground-truth benchmark of the monocular pipeline",
        ),
    ]


class MocapObserver(Observer):
    """One sequence per motion file, named by its stem."""

    def __init__(
        self,
        path: str,
        layout: str | None = None,
        units: str = "m",
        up: str = "y",
        fps: float | None = None,
        camera: str = "none",
        virtual: VirtualCamera | Mapping[str, Any] | None = None,
        perception: str = "exact",
        seed: int = 0,
    ) -> None:
        for option, value, valid in (
            ("layout", layout, LAYOUT_NAMES),
            ("units", units, tuple(UNITS)),
            ("up", up, UP_AXES),
            ("camera", camera, CAMERA_MODES),
            ("perception", perception, tuple(PERCEPTION_MODELS)),
        ):
            if value is not None and value not in valid:
                raise ConfigError(
                    f"observer.{option}={value!r} is not valid; valid: {choices(valid)}"
                )
        if camera == "none" and perception != "exact":
            raise ConfigError(
                f"observer.perception={perception} simulates what a camera's perception sees: "
                "it needs observer.camera=virtual (with camera=none the mocap is used as is)"
            )
        if fps is not None and not (np.isfinite(fps) and fps > 0):
            raise ConfigError(f"observer.fps must be a positive number, got {fps}")
        self.path = Path(path)
        self.layout = layout
        self.units = units
        self.up = up
        self.fps = None if fps is None else float(fps)
        self.camera = camera
        cam = (
            virtual if isinstance(virtual, VirtualCamera) else VirtualCamera(**dict(virtual or {}))
        )
        cam.image_size = [int(v) for v in cam.image_size]
        if len(cam.image_size) != 2 or min(cam.image_size) <= 0:
            raise ConfigError(
                f"observer.virtual.image_size must be [width, height] > 0, got {cam.image_size}"
            )
        self.virtual: VirtualCamera = cam
        self.perception = perception
        self.seed = int(seed)

    def sequences(self) -> list[str]:
        return [self.path.stem]

    def observe(self, sequence: str) -> Observations:
        if sequence != self.path.stem:
            raise ConfigError(
                f"mocap observer has no sequence {sequence!r}; valid: {choices(self.sequences())}"
            )
        where = f"observer.path={str(self.path)!r}"
        motion = read_motion(self.path, self.layout)
        fps = self.fps if self.fps is not None else motion.fps
        if fps is None:
            raise ConfigError(
                f"{where}: the file does not store its frame rate: set observer.fps "
                "(frames/s), or save it in the npz as fps=..."
            )
        notes = [f"mocap: {motion.layout} file {self.path.name}, {motion.joints.shape[0]} frames"]
        notes += [f"mocap: {n}" for n in motion.notes]
        if self.fps is not None and motion.fps is not None and abs(motion.fps - self.fps) > 1e-9:
            notes.append(f"mocap: observer.fps={self.fps:g} overrides the file's {motion.fps:g}")
        lm = landmarks(motion.joints, motion.names)
        person = to_person_frame(lm, self.units, self.up, where)
        notes += [f"mocap: {n}" for n in (*lm.notes, *person.notes)]
        body = self.virtual.to_camera(person.body)  # (T, K, 3)
        hands = self.virtual.to_camera(person.hands)  # (T, 2, 21, 3)
        hand_seen = np.isfinite(hands).all(axis=(2, 3))  # (T, 2)
        hands = np.where(hand_seen[..., None, None], hands, np.nan)
        truth = self._truth(sequence, fps, body, hands, hand_seen, notes)
        K = self.virtual.intrinsics()
        w, h = self.virtual.image_size
        common: dict[str, Any] = {
            "sequence": sequence,
            "fps": fps,
            "image_size": (w, h),
            "intrinsics": K,
            "valid": np.isfinite(body[:, _ARMS]).all(axis=(1, 2)) | hand_seen.any(axis=1),
            "truth": truth,
        }
        filmed = self._filmed(body, hands, hand_seen, K, notes, common)
        if self.camera == "virtual":
            return filmed
        # The mocap itself, whole (nothing is outside a virtual image in 3D), beside its
        # exact projections, so that every reconstruction runs on it.
        return replace(
            filmed,
            init_body_3d=body,
            init_body_3d_conf=np.isfinite(body).all(axis=-1).astype(np.float64),
            init_hand_3d=hands,
            hand_local_3d=hands - hands[:, :, :1],
            hand_local_conf=hand_seen.astype(np.float64),
        )

    def _filmed(
        self,
        body: FloatArray,
        hands: FloatArray,
        hand_seen: np.ndarray,
        K: FloatArray,
        notes: list[str],
        common: dict[str, Any],
    ) -> Observations:
        """Camera observations of the mocap through the perception model (the demo's)."""
        T = body.shape[0]
        rng = np.random.default_rng([self.seed, zlib.crc32(str(common["sequence"]).encode())])
        wrists = (_K["left_wrist"], _K["right_wrist"])
        sim = simulate(
            PERCEPTION_MODELS[self.perception], rng, body, hands, lambda p: project(p, K), wrists
        )
        image = tuple(self.virtual.image_size)
        body_seen = in_image(body, K, image) & np.isfinite(sim.body_2d).all(axis=-1)
        in_view = in_image(hands, K, image) & hand_seen[..., None]  # (T, 2, 21)
        body_2d = np.where(body_seen[..., None], sim.body_2d, 0.0)
        hand_2d = np.where(in_view[..., None], sim.hand_2d, np.nan)
        hand_2d_conf = np.where(in_view, sim.hand_2d_conf, 0.0)
        hand_local = np.where(in_view[..., None], sim.hand_local, np.nan)
        hand_local_conf = np.where(in_view.all(axis=-1), sim.hand_local_conf, 0.0)
        init_hand = np.where(in_view[..., None], sim.init_hand, np.nan)
        notes.append(
            f"mocap: virtual camera {self.virtual!r}, {self.perception} perception: "
            f"{int((~body_seen).sum())} body keypoints and {int((~in_view).any(axis=-1).sum())} "
            f"hand-frames unseen or outside the image of {T} frames"
        )
        return Observations(
            sources=("mocap",),
            body_2d=body_2d,
            body_2d_conf=np.where(body_seen, sim.body_2d_conf, 0.0),
            hand_2d=hand_2d,
            hand_2d_conf=hand_2d_conf,
            hand_local_3d=hand_local,
            hand_local_conf=hand_local_conf,
            init_body_3d=sim.init_body,
            init_body_3d_conf=np.isfinite(sim.init_body).all(axis=-1).astype(np.float64),
            init_hand_3d=init_hand,
            notes=tuple(notes),
            **common,
        )

    @staticmethod
    def _truth(
        sequence: str,
        fps: float,
        body: FloatArray,
        hands: FloatArray,
        hand_seen: np.ndarray,
        notes: list[str],
    ) -> GroundTruth | None:
        """The mocap as ground truth; None when some frame lacks an arm joint (a
        hands-only layout): the truth metrics score arms in every frame."""
        if not np.isfinite(body[:, _ARMS]).all():
            notes.append("mocap: no truth (the arms are not in every frame)")
            return None

        def pair(kind: str) -> FloatArray:
            return body[:, [_K[f"left_{kind}"], _K[f"right_{kind}"]]]

        elbows, wrists = pair("elbow"), pair("wrist")
        filled = hands.copy()
        for side in range(N_HANDS):
            neutral = canonical_hands(elbows[:, side], wrists[:, side], side)
            filled[:, side] = np.where(hand_seen[:, side, None, None], hands[:, side], neutral)
        hips = pair("hip")
        neck = body[:, _K["neck"]]
        motion = HumanMotion(
            sequence=sequence,
            fps=fps,
            shoulders=pair("shoulder"),
            elbows=elbows,
            wrists=wrists,
            hands=filled,
            valid=np.ones(body.shape[0], dtype=bool),
            hand_valid=hand_seen,
            neck=neck if np.isfinite(neck).all() else None,
            hips=hips if np.isfinite(hips).any() else None,
        )
        return GroundTruth(motion=motion)

    def __repr__(self) -> str:
        return (
            f"MocapObserver(path={str(self.path)!r}, layout={self.layout!r}, "
            f"units={self.units!r}, up={self.up!r}, fps={self.fps}, camera={self.camera!r}, "
            f"perception={self.perception!r})"
        )
