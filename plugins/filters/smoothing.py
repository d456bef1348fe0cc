"""Filter plugins: Gaussian command conditioning, linear time resampling, identity.

The paper conditions all commands (arm joints and hand channels) with a symmetric
Gaussian, eq. (gaussian), then linearly resamples the time axis to the execution speed.
The engine runs the ``filter`` group, then the ``resample`` group; both build
:class:`~retarget_framework.stages.filter.Filter` objects.

Entries (see :func:`config_entries`): ``filter/gaussian``, ``filter/none``,
``resample/resample``, ``resample/none``.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import convolve1d

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.plugins import ConfigEntry
from retarget_framework.ranges import Range, between, ranges
from retarget_framework.robot import RobotKinematics
from retarget_framework.stages.filter import Filter
from retarget_framework.types import FloatArray, RobotTrajectory

DEFAULT_SIGMA_FRAMES = 1.25  # [frames] the paper's sigma
DEFAULT_TRUNCATE = 3.0  # kernel half-width K = ceil(truncate * sigma) [frames]
# Edge handling: 'nearest' holds the first/last command beyond the sequence (what the
# robot does before it starts and after it ends); 'reflect' mirrors the sequence about
# its ends. Both keep a constant signal constant, unlike zero padding, which pulls the
# ends toward 0 rad.
EDGE_MODES = ("nearest", "reflect")
# Bounds of the options, with why: a Gaussian of 10,000 frames (5.5 min at 30 fps) flattens
# any motion already, and beyond it the kernel alone exhausts memory (sigma_frames=1e9 raised
# a MemoryError); 10 kHz is ten times the fastest joint controllers' rate (1 kHz); 2 million
# output frames are 33 min at 1 kHz (resample.fps=1e6 ran for minutes into gigabytes without
# finishing; benchmarks/refusal.py, "Measured").
MAX_SIGMA_FRAMES = 10_000.0
MAX_TRUNCATE = 10.0  # the Gaussian's tail beyond 10 sigma is below 1e-22
MAX_FPS = 10_000.0
MIN_SPEED, MAX_SPEED = 1e-3, 1e3
MAX_OUTPUT_FRAMES = 2_000_000


def _target(cls: type) -> str:
    # Derived from the class itself, so renaming it breaks registration, not a late run.
    return f"{cls.__module__}.{cls.__qualname__}"


def _check_positive(option: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{option} must be a number > 0, got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{option} must be > 0, got {value}")
    return float(value)


def _check_finite(trajectory: RobotTrajectory, who: str) -> None:
    bad = np.argwhere(~np.isfinite(trajectory.q))
    if bad.size:
        frame, column = (int(i) for i in bad[0])
        raise InputError(
            f"{who}: trajectory {trajectory.sequence!r} has a non-finite command "
            f"{trajectory.names[column]!r} at frame {frame} ({len(bad)} entries in all); "
            "the IK solver and hand adapter must hand on finite commands"
        )


def _limits(trajectory: RobotTrajectory, robot: RobotKinematics) -> tuple[FloatArray, FloatArray]:
    if tuple(trajectory.names) != tuple(robot.command_names):
        raise InputError(
            f"trajectory {trajectory.sequence!r} has commands {list(trajectory.names)}, "
            f"the robot expects {list(robot.command_names)}"
        )
    return np.asarray(robot.lower, dtype=np.float64), np.asarray(robot.upper, dtype=np.float64)


def gaussian_kernel(
    sigma_frames: float = DEFAULT_SIGMA_FRAMES, truncate: float = DEFAULT_TRUNCATE
) -> FloatArray:
    """Normalised symmetric weights g_{-K..K} of eq. (gaussian), K = ceil(truncate·sigma).

    Returns:
        (2K+1,) weights, summing to 1, ``g[K + k] = g[K - k]``.
    """
    sigma = _check_positive("filter.sigma_frames", sigma_frames)
    truncate = _check_positive("filter.truncate", truncate)
    if sigma > MAX_SIGMA_FRAMES or truncate > MAX_TRUNCATE:
        raise ConfigError(
            f"filter.sigma_frames={sigma:g}, filter.truncate={truncate:g}: valid are "
            f"sigma_frames <= {MAX_SIGMA_FRAMES:g} and truncate <= {MAX_TRUNCATE:g} (a wider "
            "Gaussian flattens any motion and its kernel alone fills the memory)"
        )
    K = math.ceil(truncate * sigma)
    k = np.arange(-K, K + 1, dtype=np.float64)
    g = np.exp(-(k**2) / (2.0 * sigma**2))
    return g / g.sum()


class GaussianFilter(Filter):
    """Symmetric Gaussian smoothing of every command over time, then clipping to limits.

    Attributes:
        sigma_frames: standard deviation [frames].
        truncate: kernel half-width in standard deviations.
        mode: edge handling, one of :data:`EDGE_MODES`.
        kernel: (2K+1,) normalised weights.
    """

    def __init__(
        self,
        sigma_frames: float = DEFAULT_SIGMA_FRAMES,
        truncate: float = DEFAULT_TRUNCATE,
        mode: str = "nearest",
    ) -> None:
        if mode not in EDGE_MODES:
            raise ConfigError(
                f"filter.mode must be one of {', '.join(map(repr, EDGE_MODES))}, got {mode!r}"
            )
        self.kernel = gaussian_kernel(sigma_frames, truncate)
        self.sigma_frames = float(sigma_frames)
        self.truncate = float(truncate)
        self.mode = mode

    def apply(self, trajectory: RobotTrajectory, robot: RobotKinematics) -> RobotTrajectory:
        lower, upper = _limits(trajectory, robot)
        if trajectory.frames == 0:
            return trajectory
        _check_finite(trajectory, repr(self))
        # One vectorised convolution along time for all (T, C) commands.
        q = convolve1d(trajectory.q, self.kernel, axis=0, mode=self.mode)
        return dataclasses.replace(trajectory, q=np.clip(q, lower, upper))

    def __repr__(self) -> str:
        return (
            f"GaussianFilter(sigma_frames={self.sigma_frames}, truncate={self.truncate}, "
            f"mode={self.mode!r})"
        )


class ResampleFilter(Filter):
    """Linear resampling of the time axis to a new frame rate and/or playback speed.

    With input rate ``fps`` and ``T`` frames, the clip lasts ``T / fps`` seconds of
    source time and ``T / (fps · speed)`` seconds of output time. Output frame ``j`` sits
    at ``t[0] + j / fps_out`` and shows source time ``t[0] + j · speed / fps_out``
    (clamped to the last source stamp), with ``round(T · fps_out / (fps · speed))``
    frames: doubling the rate doubles the frames and keeps the first and last commands.
    Commands are interpolated linearly per column; residuals and hand states, which are
    per-frame labels, take the nearest source frame.

    Attributes:
        fps: output frame rate [frames/s]; ``None`` keeps the input's.
        speed: playback speed factor (2 = twice as fast).
    """

    def __init__(self, fps: float | None = None, speed: float = 1.0) -> None:
        self.fps = None if fps is None else _check_positive("resample.fps", fps)
        self.speed = _check_positive("resample.speed", speed)
        if self.fps is not None and self.fps > MAX_FPS:
            raise ConfigError(
                f"resample.fps={self.fps:g} is above {MAX_FPS:g} frames/s, faster than any "
                f"robot controller takes commands; valid: 0 < fps <= {MAX_FPS:g}"
            )
        if not MIN_SPEED <= self.speed <= MAX_SPEED:
            raise ConfigError(
                f"resample.speed={self.speed:g} is outside [{MIN_SPEED:g}, {MAX_SPEED:g}] "
                "(a playback speed factor: 2 plays twice as fast)"
            )

    def planned_frames(self, frames: int, fps: float) -> int:
        """``round(frames · fps_out / (fps · speed))``; refused when a clip of two or more
        frames would become one, or longer than :data:`MAX_OUTPUT_FRAMES`."""
        fps_out = fps if self.fps is None else self.fps
        n_out = max(1, round(frames * fps_out / (fps * self.speed)))
        seconds = frames / fps
        if frames >= 2 and n_out < 2:
            raise InputError(
                f"{self!r}: {frames} frames at {fps:g} fps ({seconds:.2f} s) would become "
                f"{n_out} frame: a trajectory needs at least 2; valid: resample.fps >= "
                f"{2 * fps * self.speed / frames:.3g} at speed {self.speed:g}"
            )
        if n_out > MAX_OUTPUT_FRAMES:
            raise InputError(
                f"{self!r}: {frames} frames at {fps:g} fps ({seconds:.2f} s) would become "
                f"{n_out:,} frames, more than {MAX_OUTPUT_FRAMES:,}; lower resample.fps or "
                "raise resample.speed"
            )
        return n_out

    def apply(self, trajectory: RobotTrajectory, robot: RobotKinematics) -> RobotTrajectory:
        lower, upper = _limits(trajectory, robot)
        T = trajectory.frames
        fps_out = trajectory.fps if self.fps is None else self.fps
        if T == 0:
            return dataclasses.replace(trajectory, fps=fps_out)
        _check_finite(trajectory, repr(self))
        t = np.asarray(trajectory.t, dtype=np.float64)
        if T > 1 and not np.all(np.diff(t) > 0):
            raise InputError(
                f"{self!r}: trajectory {trajectory.sequence!r} has time stamps that do not "
                "increase strictly"
            )
        n_out = self.planned_frames(T, trajectory.fps)
        j = np.arange(n_out, dtype=np.float64)
        t_out = t[0] + j / fps_out  # (T',) [s] output clock
        t_src = np.minimum(t[0] + j * self.speed / fps_out, t[-1])  # (T',) [s] source clock

        # Bracketing source frames and the linear weight, shared by every column.
        if T == 1:
            lo = hi = np.zeros(n_out, dtype=np.intp)
            w = np.zeros(n_out)
        else:
            hi = np.clip(np.searchsorted(t, t_src, side="right"), 1, T - 1)
            lo = hi - 1
            w = (t_src - t[lo]) / (t[hi] - t[lo])
        q = trajectory.q[lo] * (1.0 - w)[:, None] + trajectory.q[hi] * w[:, None]
        nearest = np.where(w > 0.5, hi, lo)

        if trajectory.residual.shape[0] != T:
            raise InputError(
                f"{self!r}: trajectory {trajectory.sequence!r} has {T} frames but "
                f"{trajectory.residual.shape[0]} residuals"
            )
        residual = trajectory.residual[nearest]
        hand_states = trajectory.hand_states
        if hand_states is not None:
            left, right = (tuple(side[i] for i in nearest) for side in hand_states)
            hand_states = (left, right)
        return dataclasses.replace(
            trajectory,
            q=np.clip(q, lower, upper),
            fps=float(fps_out),
            t=t_out,
            residual=residual,
            hand_states=hand_states,
        )

    def __repr__(self) -> str:
        return f"ResampleFilter(fps={self.fps}, speed={self.speed})"


class IdentityFilter(Filter):
    """Hands the trajectory on unchanged (the ``none`` option of ``filter`` and ``resample``)."""

    def apply(self, trajectory: RobotTrajectory, robot: RobotKinematics) -> RobotTrajectory:
        return trajectory


@ranges(
    sigma_frames=Range(0.0, MAX_SIGMA_FRAMES, low_open=True, reason="wider flattens any motion"),
    truncate=Range(0.0, MAX_TRUNCATE, low_open=True, reason="kernel half-width in sigmas"),
)
@dataclass
class GaussianFilterConfig:
    """``filter=gaussian``: eq. (gaussian) of the paper on every command."""

    _target_: str = _target(GaussianFilter)
    sigma_frames: float = DEFAULT_SIGMA_FRAMES  # [frames]
    truncate: float = DEFAULT_TRUNCATE  # K = ceil(truncate * sigma_frames)
    mode: str = "nearest"  # one of EDGE_MODES


@dataclass
class NoFilterConfig:
    """``filter=none``: no temporal conditioning."""

    _target_: str = _target(IdentityFilter)


@ranges(
    fps=Range(0.0, MAX_FPS, low_open=True, reason="above any controller rate"),
    speed=between(MIN_SPEED, MAX_SPEED, "a playback speed factor"),
)
@dataclass
class ResampleConfig:
    """``resample=resample``: linear time resampling."""

    _target_: str = _target(ResampleFilter)
    fps: float | None = None  # output rate [frames/s]; None keeps the input rate
    speed: float = 1.0  # playback speed factor


@dataclass
class NoResampleConfig:
    """``resample=none``: keep the input time axis."""

    _target_: str = _target(IdentityFilter)


def config_entries() -> list[ConfigEntry]:
    """The filter and resample options this module provides."""
    return [
        ConfigEntry(
            "filter",
            "gaussian",
            GaussianFilterConfig,
            "symmetric Gaussian command conditioning (sigma = 1.25 frames)",
        ),
        ConfigEntry("filter", "none", NoFilterConfig, "no temporal conditioning"),
        ConfigEntry(
            "resample", "resample", ResampleConfig, "linear time resampling to a new fps/speed"
        ),
        ConfigEntry("resample", "none", NoResampleConfig, "keep the input time axis"),
    ]
