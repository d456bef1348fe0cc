"""Simulated perception: what real sources would report for a demo sequence.

The paper's division of labour, with each source's characteristic failure modes:

- a frame-wise body model (SAM 3D Body) gives 3D keypoints with per-frame jitter and a
  slowly drifting depth error, and poor hands: each hand's orientation is off by a
  per-frame rotation and its fingers are noisy;
- video-level body 2D keypoints with pixel noise and confidences below one;
- a dedicated hand tracker (Dyn-HaMR) gives accurate 2D landmarks and wrist-local 3D
  geometry, but misses the hand in short bursts (confidence 0, values NaN) and now and
  then reports a confident, transient artifact: one frame whose hand is rotated far from
  its neighbours (the round-trip outliers of the paper's section IV-A).

Every draw comes from one generator in a fixed order, so a configuration is reproducible.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from retarget_framework.errors import ConfigError
from retarget_framework.types import FloatArray

DRIFT_SMOOTHING_FRAMES = 15.0  # correlation time of the frame-wise depth drift [frames]
ARTIFACT_MIN_DEG, ARTIFACT_MAX_DEG = 60.0, 120.0  # rotation of a transient hand artifact


@dataclass(frozen=True)
class PerceptionModel:
    """Noise levels of the simulated sources (all zero: exact observations).

    Attributes:
        body_jitter_m: std of per-frame frame-wise 3D body keypoint noise [m].
        depth_drift_m: RMS of the slowly varying frame-wise depth error [m].
        hand_rotation_deg: std of the frame-wise hand orientation error [deg].
        finger_noise_m: std of frame-wise finger landmark noise [m].
        body_px: std of body 2D keypoint noise [px].
        hand_px: std of hand-tracker 2D landmark noise [px].
        hand_local_m: std of hand-tracker wrist-local 3D noise [m].
        missed_rate: probability that a hand-tracker miss burst starts at a frame.
        artifact_rate: probability of a transient hand artifact at a frame.
    """

    body_jitter_m: float = 0.0
    depth_drift_m: float = 0.0
    hand_rotation_deg: float = 0.0
    finger_noise_m: float = 0.0
    body_px: float = 0.0
    hand_px: float = 0.0
    hand_local_m: float = 0.0
    missed_rate: float = 0.0
    artifact_rate: float = 0.0

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"observer.{name} must be a number >= 0, got {value}")
        for name in ("missed_rate", "artifact_rate"):
            if getattr(self, name) > 0.5:
                raise ConfigError(f"observer.{name} must be <= 0.5, got {getattr(self, name)}")


# Error sizes of SAM 3D Body / Dyn-HaMR outputs. Static sizes match Table I (the frame-wise
# hand 2D error is 8.7 px on this 640 px demo, the paper's 22.4 px at its resolution); the
# temporal structure does not: these errors are independent per frame, and the frame-wise
# source's hand landmarks move 83 mm/frame² (mean second difference, the 16 sequences)
# where Table I measures 4.9 for SAM 3D Body, whose errors are mostly slow. The demo is
# therefore a harder test of the temporal terms than the paper's data; the 12 mm per-frame
# 3D jitter is what bounds the reconstruction's direction error (README, "Self-report and
# truth").
REALISTIC = PerceptionModel(
    body_jitter_m=0.012,
    depth_drift_m=0.04,
    hand_rotation_deg=14.0,
    finger_noise_m=0.006,
    body_px=3.0,
    hand_px=2.0,
    hand_local_m=0.002,
    missed_rate=0.01,
    artifact_rate=0.025,
)


class SimulatedSources(NamedTuple):
    init_body: FloatArray  # (T, K, 3) frame-wise 3D body [m, camera]
    init_hand: FloatArray  # (T, H, 21, 3) frame-wise 3D hands [m, camera]
    body_2d: FloatArray  # (T, K, 2) [px]
    body_2d_conf: FloatArray  # (T, K)
    hand_2d: FloatArray  # (T, H, 21, 2) [px]
    hand_2d_conf: FloatArray  # (T, H, 21)
    hand_local: FloatArray  # (T, H, 21, 3) wrist-local [m, camera axes]
    hand_local_conf: FloatArray  # (T, H)
    artifacts: np.ndarray  # (T, H) bool: frames with an injected artifact
    missed: np.ndarray  # (T, H) bool: frames the hand tracker missed


def _rotate_about_wrist(hands: FloatArray, rotations: FloatArray) -> FloatArray:
    """Rotate (..., 21, 3) hands about landmark 0 by (..., 3, 3) rotations."""
    local = hands - hands[..., :1, :]
    return hands[..., :1, :] + np.einsum("...ij,...kj->...ki", rotations, local)


def simulate(
    model: PerceptionModel,
    rng: np.random.Generator,
    body_cam: FloatArray,
    hands_cam: FloatArray,
    project: Callable[[FloatArray], FloatArray],
    wrist_index: tuple[int, int],
) -> SimulatedSources:
    """Corrupt exact camera-frame body (T, K, 3) and hands (T, H, 21, 3) into source outputs."""
    T, K, _ = body_cam.shape
    H = hands_cam.shape[1]
    # Frame-wise body: jitter plus a smooth depth drift along the viewing ray.
    drift = rng.standard_normal(T)
    drift = gaussian_filter1d(drift, DRIFT_SMOOTHING_FRAMES, mode="nearest")
    # Scaled to an RMS (offset included) of depth_drift_m: a short sequence's smoothed
    # noise is mostly offset, and scaling by its standard deviation alone blew that offset
    # up to 0.2 m on some sequences.
    drift *= model.depth_drift_m / max(float(np.sqrt(np.mean(drift**2))), 1e-12) if T > 1 else 0.0
    rays = body_cam / np.linalg.norm(body_cam, axis=-1, keepdims=True)
    init_body = body_cam + drift[:, None, None] * rays
    init_body = init_body + model.body_jitter_m * rng.standard_normal(body_cam.shape)
    # Frame-wise hands: wrong orientation and noisy fingers, attached at the body's wrist.
    rotvec = np.deg2rad(model.hand_rotation_deg) * rng.standard_normal((T, H, 3))
    R_err = Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix().reshape(T, H, 3, 3)
    init_hand = _rotate_about_wrist(hands_cam, R_err)
    init_hand = init_hand + model.finger_noise_m * rng.standard_normal(hands_cam.shape)
    init_hand[:, :, 0] = hands_cam[:, :, 0]
    wrists_init = init_body[:, list(wrist_index)]  # (T, H, 3)
    init_hand = init_hand - init_hand[:, :, :1] + wrists_init[:, :, None]
    # Video-level body 2D.
    body_2d = project(body_cam) + model.body_px * rng.standard_normal((T, K, 2))
    body_conf = np.clip(1.0 - np.abs(0.1 * rng.standard_normal((T, K))), 0.0, 1.0)
    if model.body_px == 0.0:
        body_conf = np.ones((T, K))
    # Hand tracker: accurate, with misses and transient artifacts.
    hand_local = hands_cam - hands_cam[:, :, :1]
    hand_local = hand_local + model.hand_local_m * rng.standard_normal(hand_local.shape)
    hand_local[:, :, 0] = 0.0
    hands_seen = hands_cam.copy()
    artifacts = rng.random((T, H)) < model.artifact_rate
    artifacts[0] = artifacts[-1] = False  # an artifact needs two neighbours
    artifacts[1:] &= ~artifacts[:-1]  # isolated frames only
    axes = rng.standard_normal((T, H, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    angles = np.deg2rad(rng.uniform(ARTIFACT_MIN_DEG, ARTIFACT_MAX_DEG, size=(T, H)))
    R_art = Rotation.from_rotvec((axes * angles[..., None]).reshape(-1, 3)).as_matrix()
    R_art = R_art.reshape(T, H, 3, 3)
    flipped = _rotate_about_wrist(hands_cam, R_art)
    hands_seen[artifacts] = flipped[artifacts]
    hand_local[artifacts] = (flipped - flipped[:, :, :1])[artifacts]
    hand_2d = project(hands_seen) + model.hand_px * rng.standard_normal((T, H, 21, 2))
    missed = np.zeros((T, H), dtype=bool)
    starts = rng.random((T, H)) < model.missed_rate
    lengths = rng.integers(1, 6, size=(T, H))
    for t, h in zip(*np.nonzero(starts), strict=True):
        missed[t : t + lengths[t, h], h] = True
    hand_2d_conf = np.where(missed[..., None], 0.0, np.ones((T, H, 21)))
    hand_local_conf = np.where(missed, 0.0, 1.0)
    hand_2d[missed] = np.nan
    hand_local[missed] = np.nan
    return SimulatedSources(
        init_body=init_body,
        init_hand=init_hand,
        body_2d=body_2d,
        body_2d_conf=body_conf,
        hand_2d=hand_2d,
        hand_2d_conf=hand_2d_conf,
        hand_local=hand_local,
        hand_local_conf=hand_local_conf,
        artifacts=artifacts,
        missed=missed,
    )
