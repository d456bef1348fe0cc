"""The ``video`` observer: its config schema and registration entry, and the observer that
checks the file, perceives it (through the cache) and converts MediaPipe's landmarks."""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.native_output import filtered_stderr
from retarget_framework.plugins import ConfigEntry
from retarget_framework.ranges import at_least, between, greater, ranges
from retarget_framework.safe_load import not_a_file
from retarget_framework.stages.observer import Observer
from retarget_framework.types import N_HANDS, SIDES, Observations
from retarget_plugins.observers.video.cache import (
    cache_path,
    default_cache_dir,
    file_sha256,
    read_cache,
    write_cache,
)
from retarget_plugins.observers.video.geometry import default_intrinsics
from retarget_plugins.observers.video.mediapipe import mediapipe_chatter, probe_video, run_mediapipe
from retarget_plugins.observers.video.observations import (
    observations_from_perception,
    turned_perception,
    upright_turns,
)
from retarget_plugins.observers.video.perception import Perception

__all__ = ["VideoObserver", "VideoObserverConfig", "config_entries"]

log = logging.getLogger(__name__)


@ranges(
    focal_px=greater(0.0, "[px]"),
    max_frames=at_least(1, "[frames]"),
    body_model_complexity=between(0, 2, "MediaPipe Pose models 0, 1, 2"),
    hand_model_complexity=between(0, 1, "MediaPipe Hands models 0, 1"),
    body_min_confidence=between(0.0, 1.0, "a confidence"),
    hand_min_detection_confidence=between(0.0, 1.0, "a confidence"),
    hand_min_tracking_confidence=between(0.0, 1.0, "a confidence"),
)
@dataclass
class VideoObserverConfig:
    """Schema of ``observer=video``.

    Attributes:
        path: the video file (any format OpenCV's FFmpeg backend reads).
        focal_px: camera focal length [px]; ``None`` estimates ``sqrt(W² + H²)``.
        max_frames: read at most this many frames from the start (``None``: all).
        mirrored: the video is a mirrored selfie view (only matters in frames without a
            body, where the hand tracker's label picks the side).
        body_model_complexity: MediaPipe Pose model 0 (lite), 1 (full), 2 (heavy).
        hand_model_complexity: MediaPipe Hands model 0 (lite) or 1 (full).
        body_min_confidence: Pose detection and tracking confidence threshold.
        hand_min_detection_confidence: Hands palm-detection threshold; low because the
            geometric assignment rejects detections far from a wrist, and a low threshold
            finds both hands in more frames (``benchmarks/video.py`` counts them).
        hand_min_tracking_confidence: Hands landmark-tracking threshold.
        cache: reuse / store perception results.
        require_body: fail, naming what is missing, when no frame shows a body (a hand
            close-up: the arms cannot be retargeted); ``false`` passes the hand-only
            observations on.
        upright: turn a rotated recording upright (the person's vertical along the
            image's x axis or upside down in most frames: a phone held sideways, a lost
            rotation flag; :mod:`~retarget_plugins.observers.upright`) before anything
            uses its keypoints.
        cache_dir: where; ``None`` means ``$XDG_CACHE_HOME/retarget_framework/perception``
            (``~/.cache/...``), shared by every run whatever its output directory.
    """

    _target_: str = "retarget_plugins.observers.video.observer.VideoObserver"
    path: str = "???"
    focal_px: float | None = None
    max_frames: int | None = None
    mirrored: bool = False
    body_model_complexity: int = 1
    hand_model_complexity: int = 1
    body_min_confidence: float = 0.5
    hand_min_detection_confidence: float = 0.1
    hand_min_tracking_confidence: float = 0.1
    require_body: bool = True
    upright: bool = True
    cache: bool = True
    cache_dir: str | None = None


def config_entries() -> list[ConfigEntry]:
    """This module's entries for the observers' registration hook."""
    return [
        ConfigEntry(
            group="observer",
            name="video",
            node=VideoObserverConfig,
            description="MediaPipe Pose (body, 3D initialisation) and Hands (hand detail) "
            "on a video file, CPU, cached",
        )
    ]


class VideoObserver(Observer):
    """One sequence per video file, named by the file's stem."""

    def __init__(
        self,
        path: str,
        focal_px: float | None = None,
        max_frames: int | None = None,
        mirrored: bool = False,
        body_model_complexity: int = 1,
        hand_model_complexity: int = 1,
        body_min_confidence: float = 0.5,
        hand_min_detection_confidence: float = 0.1,
        hand_min_tracking_confidence: float = 0.1,
        require_body: bool = True,
        upright: bool = True,
        cache: bool = True,
        cache_dir: str | None = None,
    ) -> None:
        if not path or path == "???":
            raise ConfigError("observer=video needs observer.path=<video file>")
        if focal_px is not None and not (np.isfinite(focal_px) and focal_px > 0):
            raise ConfigError(f"observer.focal_px must be a positive number [px], got {focal_px}")
        if max_frames is not None and int(max_frames) < 1:
            raise ConfigError(f"observer.max_frames must be >= 1 (or null), got {max_frames}")
        if body_model_complexity not in (0, 1, 2):
            raise ConfigError(
                f"observer.body_model_complexity must be 0, 1 or 2, got {body_model_complexity}"
            )
        if hand_model_complexity not in (0, 1):
            raise ConfigError(
                f"observer.hand_model_complexity must be 0 or 1, got {hand_model_complexity}"
            )
        for option, value in (
            ("body_min_confidence", body_min_confidence),
            ("hand_min_detection_confidence", hand_min_detection_confidence),
            ("hand_min_tracking_confidence", hand_min_tracking_confidence),
        ):
            if not 0.0 <= float(value) <= 1.0:
                raise ConfigError(f"observer.{option} must be in [0, 1], got {value}")
        self.path = Path(path).expanduser()
        self.focal_px = None if focal_px is None else float(focal_px)
        self.max_frames = None if max_frames is None else int(max_frames)
        self.mirrored = bool(mirrored)
        self.settings: dict[str, Any] = {
            "body_model_complexity": int(body_model_complexity),
            "hand_model_complexity": int(hand_model_complexity),
            "body_min_confidence": float(body_min_confidence),
            "hand_min_detection_confidence": float(hand_min_detection_confidence),
            "hand_min_tracking_confidence": float(hand_min_tracking_confidence),
            "max_frames": self.max_frames,
        }
        self.require_body = bool(require_body)
        self.upright = bool(upright)
        self.cache = bool(cache)
        # The default location is created (or replaced by a fallback) only if it is used.
        self.cache_dir = (
            Path(cache_dir).expanduser() if cache_dir else default_cache_dir(create=self.cache)
        )
        # Validate the input before the run writes anything: a cached result proves the
        # file decoded completely once; otherwise every frame is decoded now.
        if not self.path.is_file():
            raise InputError(f"observer.path={path!r}: {not_a_file(self.path, 'a video file')}")
        self._sha256 = file_sha256(self.path)
        self._probe: tuple[int, int, float, int] | None = None
        if self.cached() is None:
            self._probe = probe_video(self.path, self.max_frames)

    @property
    def cache_file(self) -> Path:
        """Where this video's perception under these settings is cached."""
        return cache_path(self.cache_dir, self.path, self._sha256, self.settings)

    def cached(self) -> Perception | None:
        """The cached perception, ``None`` without one (or with the cache off)."""
        return read_cache(self.cache_file) if self.cache else None

    def sequences(self) -> list[str]:
        return [self.path.stem]

    def perceive(self) -> Perception:
        """MediaPipe's raw output for the video, from the cache when possible."""
        return self._perceive()[0]

    def _perceive(self) -> tuple[Perception, bool]:
        """:meth:`perceive`, and whether the result was read from the cache."""
        cached = self.cached()
        if cached is not None:
            log.info("perception of %s read from cache %s", self.path.name, self.cache_file)
            return cached, True
        width, height, fps, frames = self._probe or probe_video(self.path, self.max_frames)
        with filtered_stderr(mediapipe_chatter):
            result = run_mediapipe(self.path, frames, self.settings, fps, (width, height))
        log.info(
            "MediaPipe on %s: %d frames in %.1f s (%.1f frames/s)",
            self.path.name,
            frames,
            result.seconds,
            frames / max(result.seconds, 1e-9),
        )
        if self.cache:
            write_cache(self.cache_file, result)
        return result, False

    def observe(self, sequence: str) -> Observations:
        if sequence != self.path.stem:
            raise ConfigError(
                f"video observer has no sequence {sequence!r}; valid: {self.path.stem!r}"
            )
        perception, from_cache = self._perceive()
        turns = upright_turns(perception) if self.upright else 0
        if turns:
            perception = turned_perception(perception, turns)
        K = default_intrinsics(perception.width, perception.height, self.focal_px)
        obs = observations_from_perception(
            perception, K, sequence=sequence, mirrored=self.mirrored, source=str(self.path)
        )
        body_3d = obs.init_body_3d
        if self.require_body and (body_3d is None or not np.isfinite(body_3d).any()):
            seen = obs.hand_local_conf > 0 if obs.hand_local_conf is not None else None
            hands = (
                ", ".join(f"{SIDES[s]} hand in {int(seen[:, s].sum())}" for s in range(N_HANDS))
                if seen is not None
                else "no hand"
            )
            raise InputError(
                f"{self.path}: MediaPipe Pose found no body (shoulders, elbows, wrists) in any "
                f"of its {obs.frames} frames ({hands} of them), so the arms cannot be "
                "retargeted: the video shows no torso (a hand close-up?). Film the upper body, "
                "or set observer.require_body=false to pass the hand-only observations to a "
                "reconstruction that can use them"
            )
        notes = list(obs.notes)
        if turns:
            notes.append(
                f"video: a rotated recording (the person's vertical {90 * turns}° clockwise "
                "from the image's up in most frames): the keypoints were turned upright "
                "before reconstruction (observer.upright=false keeps them as recorded)"
            )
        if self.focal_px is None:
            notes.append(
                f"video: focal length estimated as sqrt(W²+H²) = {K[0, 0]:.0f} px "
                "(set observer.focal_px=<px> if known)"
            )
        fps = perception.frames / max(perception.seconds, 1e-9)
        timing = f"{perception.frames} frames in {perception.seconds:.1f} s ({fps:.1f} frames/s)"
        # A cached result's time is the run that computed it, not this one (whose observe
        # stage only read the file): say so, or a report would quote it as this run's.
        notes.append(
            f"video: MediaPipe perception read from the cache {self.cache_file} (cached "
            f"timing, measured when it was computed: {timing})"
            if from_cache
            else f"video: MediaPipe perception {timing}"
        )
        return replace(
            obs, video_path=str(self.path), video_quarter_turns=turns, notes=tuple(notes)
        )

    def __repr__(self) -> str:
        settings = ", ".join(f"{k}={v}" for k, v in self.settings.items())
        return (
            f"VideoObserver(path={str(self.path)!r}, focal_px={self.focal_px}, "
            f"mirrored={self.mirrored}, require_body={self.require_body}, "
            f"upright={self.upright}, {settings})"
        )
