"""The ``demo`` observer: synthetic upper-body and hand motion with known ground truth.

The built-in, file-free default input. A kinematic human (:mod:`.skeleton`) performs the
sequences of :mod:`.sequences` in front of a pinhole camera: the paper's ten signs and six
reach-to-grasp motions (``observer.sequence=all``, the default), and harder ones
(``hard``: torso turns and leans, oblique cameras, a fists-at-face start, hands close
together, hands leaving the image); ``everything`` runs both. The observer returns the 2D
projections, the frame-wise 3D initialisation (exact or through simulated perception,
optionally with Gaussian noise) and the ground truth. A keypoint outside the image is
reported unseen (confidence 0; NaN hand values) in every perception mode; the truth keeps
it.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from retarget_framework.errors import ConfigError, choices
from retarget_framework.geometry import project
from retarget_framework.plugins import ConfigEntry
from retarget_framework.ranges import anything, between, ranges
from retarget_framework.stages.observer import Observer
from retarget_framework.types import (
    BODY_KEYPOINTS,
    N_BODY,
    N_HAND_LANDMARKS,
    N_HANDS,
    BoolArray,
    FloatArray,
    GroundTruth,
    HumanMotion,
    Observations,
)
from retarget_plugins.observers.demo.perception import REALISTIC, PerceptionModel, simulate
from retarget_plugins.observers.demo.sequences import (
    GRASP_POINT_HAND,
    HAND_STATES,
    HARD_SEQUENCES,
    LIBRARY,
    SEQUENCES,
    CameraPose,
    Sampled,
    SequenceSpec,
    sample,
)
from retarget_plugins.observers.demo.skeleton import (
    MIRROR_SAGITTAL,
    R_BODY_TO_CAMERA,
    BodyDimensions,
    Pose,
    forward_kinematics,
    right_arm_fk,
    rot_y,
    rot_z,
    torso_rotation,
    turn_torso,
)

__all__ = [
    "HAND_STATES",
    "HARD_SEQUENCES",
    "LIBRARY",
    "SELECTIONS",
    "SEQUENCES",
    "DemoObserver",
    "DemoObserverConfig",
    "config_entries",
]

ALL = "all"
# Named sets of sequences (observer.sequence=<set>), each in library order. `all` stays
# the paper's sixteen: its tables are computed on them.
SELECTIONS: dict[str, tuple[str, ...]] = {
    ALL: tuple(SEQUENCES),
    "hard": tuple(HARD_SEQUENCES),
    "everything": tuple(LIBRARY),
}
IMAGE_SIZE = (640, 480)  # (width, height) [px]
FOCAL_PX = 600.0  # [px]
# Shoulder midpoint in camera coordinates [m]: 2.5 m in front of the camera, slightly
# above the optical axis so that head and hands both stay in view.
BODY_ORIGIN_CAMERA: FloatArray = np.array([0.0, -0.2, 2.5])


@ranges(
    seed=anything("any integer seed"),
    fps=between(1.0, 1000.0, "[frames/s]"),
    noise_m=between(0.0, 1.0, "std of the 3D noise [m]"),
    noise_px=between(0.0, 1000.0, "std of the 2D noise [px]"),
    frames_scale=between(0.01, 100.0, "time stretch"),
)
@dataclass
class DemoObserverConfig:
    """Schema of ``observer=demo``.

    Attributes:
        sequence: one library name, or a set in library order: ``"all"`` (the paper's
            16), ``"hard"`` (the harder ones) or ``"everything"`` (both).
        seed: seeds the noise generator (per sequence, so one sequence's noise does not
            depend on which others are generated).
        fps: frame rate [frames/s]; the motion's duration in seconds is fixed.
        noise_m: std of Gaussian noise on the frame-wise 3D initialisation [m].
        noise_px: std of Gaussian noise on the 2D keypoints [px].
        frames_scale: time stretch (2 plays every sequence at half speed, twice the frames).
        perception: ``exact`` (observations are the projections of the truth) or
            ``realistic`` (the simulated sources of :mod:`.perception`: noisy frame-wise
            3D with poor hands, noisy 2D, a hand tracker with misses and transient
            artifacts). ``noise_m``/``noise_px`` add on top of either.
    """

    _target_: str = "retarget_plugins.observers.demo.DemoObserver"
    sequence: str = ALL
    seed: int = 0
    fps: float = 30.0
    noise_m: float = 0.0
    noise_px: float = 0.0
    frames_scale: float = 1.0
    perception: str = "exact"


PERCEPTION_MODELS = {"exact": PerceptionModel(), "realistic": REALISTIC}


def config_entries() -> list[ConfigEntry]:
    """This package's entries for the observers' registration hook."""
    return [
        ConfigEntry(
            group="observer",
            name="demo",
            node=DemoObserverConfig,
            description="synthetic signs and reach-to-grasp motions with ground truth, no "
            f"input files: the paper's {len(SEQUENCES)} (all) and {len(HARD_SEQUENCES)} harder "
            "ones (hard: turned and leaning torsos, oblique cameras, a fists-at-face start, "
            "hands close together, hands leaving the image)",
        )
    ]


def intrinsics() -> FloatArray:
    """(3, 3) pinhole matrix of the demo camera [px]."""
    w, h = IMAGE_SIZE
    return np.array([[FOCAL_PX, 0.0, w / 2.0], [0.0, FOCAL_PX, h / 2.0], [0.0, 0.0, 1.0]])


def camera_extrinsics(camera: CameraPose) -> tuple[FloatArray, FloatArray]:
    """(3, 3) rotation and (3,) translation [m] of ``p_camera = R · p_body + t``.

    The frontal camera's rig is turned about the body origin (the upright shoulder
    midpoint) by the azimuth about the vertical and the elevation about the lateral axis,
    so the origin keeps its camera coordinates: it stays in view for every camera.
    """
    rig = rot_z(np.deg2rad(camera.azimuth_deg)) @ rot_y(-np.deg2rad(camera.elevation_deg))
    t = BODY_ORIGIN_CAMERA.copy()
    t[2] = camera.distance_m
    return R_BODY_TO_CAMERA @ rig.T, t


def body_to_camera(points_body: FloatArray, camera: CameraPose | None = None) -> FloatArray:
    """(..., 3) body-frame points [m] -> camera coordinates (default: the frontal camera)."""
    R, t = camera_extrinsics(CameraPose() if camera is None else camera)
    return points_body @ R.T + t


def in_image(points_camera: FloatArray, K: FloatArray, image_size: tuple[int, int]) -> BoolArray:
    """(...) whether (..., 3) camera points are in front of the camera and project into
    the image: 0 <= u < width and 0 <= v < height [px]."""
    w, h = image_size
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = project(points_camera, K)
    u, v = uv[..., 0], uv[..., 1]
    return (points_camera[..., 2] > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)


class DemoObserver(Observer):
    """Generates the library sequences; deterministic for a given configuration."""

    def __init__(
        self,
        sequence: str = ALL,
        seed: int = 0,
        fps: float = 30.0,
        noise_m: float = 0.0,
        noise_px: float = 0.0,
        frames_scale: float = 1.0,
        perception: str = "exact",
    ) -> None:
        if perception not in PERCEPTION_MODELS:
            raise ConfigError(
                f"observer.perception={perception!r} is not a perception model; valid: "
                f"{choices(PERCEPTION_MODELS)}"
            )
        self.perception = perception
        if sequence not in SELECTIONS and sequence not in LIBRARY:
            raise ConfigError(
                f"observer.sequence={sequence!r} is not a demo sequence or set; valid: "
                f"{choices([*SELECTIONS, *LIBRARY])}"
            )
        for option, value in (("fps", fps), ("frames_scale", frames_scale)):
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"observer.{option} must be a positive number, got {value}")
        for option, value in (("noise_m", noise_m), ("noise_px", noise_px)):
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"observer.{option} must be >= 0, got {value}")
        self.sequence = sequence
        self.seed = int(seed)
        self.fps = float(fps)
        self.noise_m = float(noise_m)
        self.noise_px = float(noise_px)
        self.frames_scale = float(frames_scale)
        self.dims = BodyDimensions()

    def sequences(self) -> list[str]:
        return list(SELECTIONS.get(self.sequence, (self.sequence,)))

    def _spec(self, sequence: str) -> SequenceSpec:
        spec = LIBRARY.get(sequence)
        if spec is None or sequence not in self.sequences():
            raise ConfigError(
                f"demo observer has no sequence {sequence!r}; valid: {choices(self.sequences())}"
            )
        return spec

    def _times_s(self, spec: SequenceSpec) -> FloatArray:
        """(T,) frame times on the motion's own clock [s]."""
        T = round(spec.duration_s * self.fps * self.frames_scale) + 1
        return np.arange(T) / (self.fps * self.frames_scale)

    def torso_frames_camera(self, sequence: str) -> FloatArray:
        """(T, 3, 3) the true torso frame per frame: columns forward, left, up of the
        person's torso in camera coordinates (identity torso = the camera-aligned axes
        ``R_CAMERA_TO_ROBOT.T`` of a frontal view). It is the frame that the true
        shoulders and hips span (spine hip midpoint → shoulder midpoint, shoulder line)."""
        spec = self._spec(sequence)
        R_view, _ = camera_extrinsics(spec.camera)
        return R_view @ torso_rotation(sample(spec, self._times_s(spec)).torso)

    def observe(self, sequence: str) -> Observations:
        spec = self._spec(sequence)
        times_s = self._times_s(spec)
        T = times_s.shape[0]
        sampled = sample(spec, times_s)
        pose = forward_kinematics(sampled.arm, sampled.hand, self.dims)
        if spec.moves_torso:
            # Skipped for an upright torso, where it would only round the positions (the
            # paper's sixteen keep their exact observations).
            pose = turn_torso(pose, sampled.torso, self.dims)
        truth = self._truth(spec, pose, sampled)
        rng = np.random.default_rng([self.seed, zlib.crc32(sequence.encode())])
        K = intrinsics()

        body_cam = body_to_camera(_body_keypoints(pose), spec.camera)  # (T, K, 3)
        hands_cam = truth.motion.hands
        init_body = body_cam + self._noise(rng, self.noise_m, body_cam.shape)
        init_hand = hands_cam + self._noise(rng, self.noise_m, hands_cam.shape)
        body_2d = project(body_cam, K) + self._noise(rng, self.noise_px, (T, N_BODY, 2))
        hand_2d = project(hands_cam, K) + self._noise(
            rng, self.noise_px, (T, N_HANDS, N_HAND_LANDMARKS, 2)
        )
        hand_local = init_hand - init_hand[:, :, :1]
        body_conf = np.ones((T, N_BODY))
        hand_2d_conf = np.ones((T, N_HANDS, N_HAND_LANDMARKS))
        hand_local_conf = np.ones((T, N_HANDS))
        notes = [f"demo: synthetic {spec.kind} sequence {sequence!r}: {spec.description}"]
        if self.perception != "exact":
            wrists = (BODY_KEYPOINTS.index("left_wrist"), BODY_KEYPOINTS.index("right_wrist"))
            sim = simulate(
                PERCEPTION_MODELS[self.perception],
                rng,
                init_body,
                init_hand,
                lambda p: project(p, K),
                wrists,
            )
            init_body, init_hand = sim.init_body, sim.init_hand
            body_2d = sim.body_2d + (body_2d - project(body_cam, K))
            body_conf, hand_2d, hand_2d_conf = sim.body_2d_conf, sim.hand_2d, sim.hand_2d_conf
            hand_local, hand_local_conf = sim.hand_local, sim.hand_local_conf
            notes.append(
                f"demo: {self.perception} perception: {int(sim.artifacts.sum())} transient hand "
                f"artifacts and {int(sim.missed.sum())} missed hand detections injected"
            )
        # What the camera cannot see is unseen in every perception mode (the truth keeps
        # it). Body 2D keeps its values at confidence 0, as body trackers extrapolate
        # keypoints outside the frame; a hand landmark outside has no 2D, wrist-local or
        # frame-wise 3D value, and a hand with any landmark outside has no wrist-local
        # hand (confidence 0). The frame-wise 3D body, a whole-body model's prediction,
        # keeps every joint.
        body_seen = in_image(body_cam, K, IMAGE_SIZE)  # (T, K)
        hand_seen = in_image(hands_cam, K, IMAGE_SIZE)  # (T, H, 21)
        body_conf = np.where(body_seen, body_conf, 0.0)
        hand_2d = np.where(hand_seen[..., None], hand_2d, np.nan)
        hand_2d_conf = np.where(hand_seen, hand_2d_conf, 0.0)
        hand_local = np.where(hand_seen[..., None], hand_local, np.nan)
        hand_local_conf = np.where(hand_seen.all(axis=-1), hand_local_conf, 0.0)
        init_hand = np.where(hand_seen[..., None], init_hand, np.nan)
        if not (body_seen.all() and hand_seen.all()):
            notes.append(
                f"demo: outside the image, reported unseen: {int((~hand_seen).sum())} hand "
                f"landmarks ({int((~hand_seen).any(axis=-1).sum())} hand-frames) and "
                f"{int((~body_seen).sum())} body keypoints"
            )
        return Observations(
            sequence=sequence,
            fps=self.fps,
            image_size=IMAGE_SIZE,
            intrinsics=K,
            valid=np.ones(T, dtype=bool),
            sources=("demo",),
            body_2d=body_2d,
            body_2d_conf=body_conf,
            hand_2d=hand_2d,
            hand_2d_conf=hand_2d_conf,
            hand_local_3d=hand_local,
            hand_local_conf=hand_local_conf,
            init_body_3d=init_body,
            init_body_3d_conf=body_conf,
            init_hand_3d=init_hand,
            truth=truth,
            notes=tuple(notes),
        )

    @staticmethod
    def _noise(rng: np.random.Generator, std: float, shape: tuple[int, ...]) -> FloatArray:
        # Draw even when std == 0 so every array's noise is the same for any std.
        return std * rng.standard_normal(shape)

    def _truth(self, spec: SequenceSpec, pose: Pose, sampled: Sampled) -> GroundTruth:
        states, arm_angles = sampled.states, sampled.arm
        T = arm_angles.shape[0]
        camera = spec.camera
        motion = HumanMotion(
            sequence=spec.name,
            fps=self.fps,
            shoulders=body_to_camera(pose.shoulders, camera),
            elbows=body_to_camera(pose.elbows, camera),
            wrists=body_to_camera(pose.wrists, camera),
            hands=body_to_camera(pose.hands, camera),
            valid=np.ones(T, dtype=bool),
            hand_valid=np.ones((T, N_HANDS), dtype=bool),
            neck=body_to_camera(pose.neck, camera),
            hips=body_to_camera(pose.hips, camera),
        )
        onset: int | None = None
        obj: FloatArray | None = None
        if spec.grasp_side is not None:
            side = spec.grasp_side
            grasping = np.flatnonzero(np.asarray(states[side]) == "grasp")
            onset = int(grasping[0]) if grasping.size else None
            point = _grasp_point_body(arm_angles[-1, side], side, self.dims)
            if spec.moves_torso:
                # The object is where the hand holds it in the last frame, torso turned.
                R_last = torso_rotation(sampled.torso[-1])
                pivot = self.dims.hip_midpoint_body
                point = pivot + R_last @ (point - pivot)
            obj = body_to_camera(point, camera)
        return GroundTruth(
            motion=motion,
            hand_states=states,
            grasp_onset_frame=onset,
            object_position_camera=obj,
            kind=spec.kind,
        )

    def __repr__(self) -> str:
        return (
            f"DemoObserver(sequence={self.sequence!r}, seed={self.seed}, fps={self.fps}, "
            f"noise_m={self.noise_m}, noise_px={self.noise_px}, "
            f"frames_scale={self.frames_scale}, perception={self.perception!r})"
        )


def _body_keypoints(pose: Pose) -> FloatArray:
    """(T, K, 3) body-frame keypoints in :data:`BODY_KEYPOINTS` order."""
    parts = {
        "nose": pose.nose,
        "neck": pose.neck,
        "left_shoulder": pose.shoulders[:, 0],
        "right_shoulder": pose.shoulders[:, 1],
        "left_elbow": pose.elbows[:, 0],
        "right_elbow": pose.elbows[:, 1],
        "left_wrist": pose.wrists[:, 0],
        "right_wrist": pose.wrists[:, 1],
        "left_hip": pose.hips[:, 0],
        "right_hip": pose.hips[:, 1],
    }
    return np.stack([parts[name] for name in BODY_KEYPOINTS], axis=1)


def _grasp_point_body(arm_angles: FloatArray, side: int, dims: BodyDimensions) -> FloatArray:
    """(3,) centre of the grasped object [m, body frame] for one side's (7,) arm angles."""
    chain = right_arm_fk(arm_angles, dims)
    point = chain.wrist + chain.hand_rotation @ GRASP_POINT_HAND
    return point @ MIRROR_SAGITTAL if side == 0 else point
