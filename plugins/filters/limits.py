"""Joint velocity (and acceleration) limits: ``limits=clamp`` (default), ``retime``, ``none``.

A 7-DoF arm cannot follow a command that moves a joint faster than its motor, and the
Gaussian filter only smears a jump over a few frames. This stage guarantees the robot's
limits (``RobotKinematics.velocity_limit``, from the URDF's ``velocity`` attribute, and
``acceleration_limit`` where the robot plugin states one) on the commands it is given,
with every arm joint also held to ``max_arm_speed_deg_s`` (default
:data:`MAX_ARM_SPEED_DEG_S`; 0 = the robot's limits alone). A URDF's ``velocity`` is often
the motor's no-load speed (the G1 states 22–37 rad/s, 1,300–2,100°/s: 70°/frame at 30
fps), not a speed anyone commands an arm at next to a person; the cap is the product's
command policy, the robot's own limits stay what the validator checks.
The engine runs it after the filter, again after ``resample`` (a faster playback cannot
re-create a violation), and alternates it with the clearance stage until both hold.

``clamp`` keeps the timing and moves as little as possible: per command j, the trajectory
x closest to the given q (least squares) whose steps stay within the limit,

    min_x  Σ_t (x_t − q_t)²   s.t.  |x_{t+1} − x_t| ≤ s_t = scale · v_j · Δt_t,

a convex problem solved by ADMM with the constraint split z = Dx (D the first difference;
the x-update is one banded Cholesky solve shared by every command), followed by one
forward pass that makes the steps exactly feasible. The projection never leaves the
range [min q, max q] (clipping x to it keeps every step within the bound and moves x
closer to q), so it cannot create a position-limit violation. A jump becomes a ramp
centred on it; commands within their limits are returned bit for bit. Acceleration
limits are reported by the validator, and enforced by ``retime``.

``retime`` keeps the path and slows the clock where it is too fast: interval t is
stretched by r_t = max(1, max_j |Δq_tj| / (scale · v_j Δt_t), √(max_j |Δ²q_tj| /
(scale · a_j Δt_t²))), eased in and out over neighbouring intervals, and the stretched
path is resampled at the input rate (linear interpolation, so no output step is faster
than the fastest stretched segment, which is within the limit). The trajectory gets
longer (``limits.duration_s`` in the metrics); stretching is capped at ``max_slowdown``,
beyond which the remainder is clamped.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_solve_banded, cholesky_banded
from scipy.ndimage import gaussian_filter1d, maximum_filter1d

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.plugins import ConfigEntry
from retarget_framework.ranges import Range, between, ranges
from retarget_framework.robot import RobotKinematics
from retarget_framework.stages.filter import Filter
from retarget_framework.types import FloatArray, RobotTrajectory

ADMM_RHO = 1.0  # penalty of the split z = Dx (the problem is unit-free per command)
ADMM_RELAXATION = 1.6  # over-relaxation α of the z-update (1.5–1.8 is the usual range)
ADMM_MAX_ITERATIONS = 5000
ADMM_TOLERANCE_RAD = 1e-10  # stop when ‖Dx − z‖∞ and the change of z are below this
EASE_FRAMES = 2.0  # σ of the slowdown's easing in and out [frames]
MAX_SLOWDOWN_BOUND = 100.0  # largest accepted limits.max_slowdown
# Arm joint speed cap [deg/s] (4.4 rad/s: 10°/frame at 25 fps, 8.3°/frame at 30). A fast
# signer moves some joints faster (the G1 following sign_hand_estimation_b.pose uncapped:
# 16.4°/frame, 490°/s, for a few frames); the cap trades that lag for commands an arm can
# be sent next to a person. The Haier S01's rated 4 rad/s is below it, so it changes
# nothing there. A motion that must be followed faster raises it; 0 switches it off.
MAX_ARM_SPEED_DEG_S = 250.0
MAX_ARM_SPEED_BOUND = 100_000.0  # largest accepted limits.max_arm_speed_deg_s [deg/s]


def _check_scale(option: str, value: float, upper: float) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{option} must be a number in (0, {upper:g}], got {value!r}")
    if not (math.isfinite(value) and 0 < value <= upper):
        raise ConfigError(f"{option} must be in (0, {upper:g}], got {value}")
    return float(value)


def _intervals(trajectory: RobotTrajectory, who: str) -> FloatArray:
    """(T-1,) durations of the trajectory's intervals [s], checked."""
    q = trajectory.q
    if not np.all(np.isfinite(q)):
        bad = np.argwhere(~np.isfinite(q))[0]
        raise InputError(
            f"{who}: trajectory {trajectory.sequence!r} has a non-finite command at frame "
            f"{int(bad[0])} ({trajectory.names[int(bad[1])]})"
        )
    dt = np.diff(np.asarray(trajectory.t, dtype=np.float64))
    if not np.all(dt > 0):
        raise InputError(
            f"{who}: trajectory {trajectory.sequence!r} has time stamps that do not increase"
        )
    return dt


def _check_cap(value: float) -> float:
    option = "limits.max_arm_speed_deg_s"
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{option} must be a number of deg/s (0 = no cap), got {value!r}")
    if not (math.isfinite(value) and 0 <= value <= MAX_ARM_SPEED_BOUND):
        raise ConfigError(
            f"{option} must be in [0, {MAX_ARM_SPEED_BOUND:g}] deg/s (0 = no cap), got {value}"
        )
    return float(value)


def velocity_bounds(robot: RobotKinematics, scale: float, max_arm_speed_deg_s: float) -> FloatArray:
    """(C,) |q̇| bound per command [rad/s]: ``scale`` × the robot's limits, the arm joints
    (the first ``robot.arm_dof`` commands) at most ``max_arm_speed_deg_s`` (0: no cap)."""
    v = scale * np.asarray(robot.velocity_limit, dtype=np.float64)
    if max_arm_speed_deg_s > 0:
        v = v.copy()
        v[: robot.arm_dof] = np.minimum(v[: robot.arm_dof], np.deg2rad(max_arm_speed_deg_s))
    return v


def step_bounds(trajectory: RobotTrajectory, velocity: FloatArray) -> FloatArray:
    """(T-1, C) largest allowed |Δq| per interval and command [rad] (``inf``: no limit)
    for (C,) speed bounds ``velocity`` [rad/s]."""
    dt = np.diff(np.asarray(trajectory.t, dtype=np.float64))
    return velocity[None, :] * dt[:, None]


def project_steps(q: FloatArray, bound: FloatArray) -> FloatArray:
    """The least-squares closest x (T, n) to q (T, n) with |x[t+1] − x[t]| ≤ bound[t]
    (T-1, n) (module docstring). Columns whose steps are within their bounds come back
    unchanged; the others are projected by ADMM and made exactly feasible."""
    q = np.asarray(q, dtype=np.float64)
    x = q.copy()
    T = q.shape[0]
    if T < 2:
        return x
    over = np.any(np.abs(np.diff(q, axis=0)) > bound, axis=0)
    if not over.any():
        return x
    cols = np.flatnonzero(over)
    qc, s = q[:, cols], bound[:, cols]
    # x-update matrix I + ρ DᵀD (tridiagonal, symmetric positive definite), upper form.
    diag = np.full(T, 1.0 + 2.0 * ADMM_RHO)
    diag[[0, -1]] = 1.0 + ADMM_RHO
    banded = np.zeros((2, T))
    banded[0, 1:] = -ADMM_RHO
    banded[1] = diag
    factor = cholesky_banded(banded)
    z = np.clip(np.diff(qc, axis=0), -s, s)
    u = np.zeros_like(z)
    xc = qc
    for _ in range(ADMM_MAX_ITERATIONS):
        w = z - u  # (T-1, n): Dᵀ w
        rhs = qc.copy()
        rhs[:-1] -= ADMM_RHO * w
        rhs[1:] += ADMM_RHO * w
        xc = cho_solve_banded((factor, False), rhs)
        dx = np.diff(xc, axis=0)
        dx_relaxed = ADMM_RELAXATION * dx + (1.0 - ADMM_RELAXATION) * z
        z_new = np.clip(dx_relaxed + u, -s, s)
        u += dx_relaxed - z_new
        converged = (
            np.abs(dx - z_new).max() < ADMM_TOLERANCE_RAD
            and np.abs(z_new - z).max() < ADMM_TOLERANCE_RAD
        )
        z = z_new
        if converged:
            break
    # Exactly feasible: a forward pass within the bounds (moves x by the ADMM residual).
    lo, hi = qc.min(axis=0), qc.max(axis=0)
    xc = np.clip(xc, lo, hi)
    for t in range(1, T):
        xc[t] = np.clip(xc[t], xc[t - 1] - s[t - 1], xc[t - 1] + s[t - 1])
    x[:, cols] = xc
    return x


class ClampLimits(Filter):
    """``limits=clamp``: least-squares projection onto the velocity limits at the
    original timing (module docstring)."""

    def __init__(
        self, scale: float = 1.0, max_arm_speed_deg_s: float = MAX_ARM_SPEED_DEG_S
    ) -> None:
        self.scale = _check_scale("limits.scale", scale, 1.0)
        self.max_arm_speed_deg_s = _check_cap(max_arm_speed_deg_s)

    def apply(self, trajectory: RobotTrajectory, robot: RobotKinematics) -> RobotTrajectory:
        if trajectory.frames < 2:
            return trajectory
        _intervals(trajectory, repr(self))
        velocity = velocity_bounds(robot, self.scale, self.max_arm_speed_deg_s)
        q = project_steps(trajectory.q, step_bounds(trajectory, velocity))
        return dataclasses.replace(trajectory, q=np.clip(q, robot.lower, robot.upper))

    def __repr__(self) -> str:
        return f"ClampLimits(scale={self.scale}, max_arm_speed_deg_s={self.max_arm_speed_deg_s:g})"


def slowdown(
    trajectory: RobotTrajectory,
    robot: RobotKinematics,
    scale: float,
    max_arm_speed_deg_s: float = 0.0,
) -> FloatArray:
    """(T-1,) factor ≥ 1 by which each interval must be stretched to respect the
    velocity (:func:`velocity_bounds`) and acceleration limits (before easing)."""
    dt = _intervals(trajectory, "limits")
    q = trajectory.q
    step = np.abs(np.diff(q, axis=0))  # (T-1, C)
    velocity = velocity_bounds(robot, scale, max_arm_speed_deg_s)
    with np.errstate(divide="ignore", invalid="ignore"):
        r_v = np.nan_to_num(step / (velocity * dt[:, None]), nan=0.0)
    r = np.maximum(1.0, r_v.max(axis=1))
    acc = robot.acceleration_limit
    if q.shape[0] >= 3 and np.isfinite(acc).any():
        second = np.abs(q[2:] - 2.0 * q[1:-1] + q[:-2])  # (T-2, C)
        dt2 = (0.5 * (dt[1:] + dt[:-1])) ** 2
        r_a = np.sqrt(np.nan_to_num(second / (scale * acc * dt2[:, None]), nan=0.0)).max(axis=1)
        # A second difference belongs to the two intervals around its frame.
        r[1:] = np.maximum(r[1:], r_a)
        r[:-1] = np.maximum(r[:-1], r_a)
    return r


class RetimeLimits(Filter):
    """``limits=retime``: slows the timeline where the motion is too fast (module
    docstring); the path is kept, the trajectory gets longer."""

    def __init__(
        self,
        scale: float = 1.0,
        max_slowdown: float = 10.0,
        max_arm_speed_deg_s: float = MAX_ARM_SPEED_DEG_S,
    ) -> None:
        self.scale = _check_scale("limits.scale", scale, 1.0)
        self.max_arm_speed_deg_s = _check_cap(max_arm_speed_deg_s)
        if isinstance(max_slowdown, bool) or not isinstance(max_slowdown, numbers.Real):
            raise ConfigError(f"limits.max_slowdown must be a number, got {max_slowdown!r}")
        if not (1.0 <= max_slowdown <= MAX_SLOWDOWN_BOUND):
            raise ConfigError(
                f"limits.max_slowdown must be in [1, {MAX_SLOWDOWN_BOUND:g}], got {max_slowdown}"
            )
        self.max_slowdown: float = float(max_slowdown)
        self._clamp: ClampLimits = ClampLimits(scale, max_arm_speed_deg_s)

    def planned_frames(self, frames: int, fps: float) -> int:
        # Data-dependent; at most every interval stretched by max_slowdown.
        return frames

    def apply(self, trajectory: RobotTrajectory, robot: RobotKinematics) -> RobotTrajectory:
        T = trajectory.frames
        if T < 2:
            return trajectory
        r = slowdown(trajectory, robot, self.scale, self.max_arm_speed_deg_s)
        if not np.any(r > 1.0):
            return trajectory
        # Ease in and out: the slowdown spreads over neighbouring intervals, never below
        # what an interval needs.
        eased = gaussian_filter1d(maximum_filter1d(r, size=3, mode="nearest"), EASE_FRAMES)
        r = np.minimum(np.maximum(r, eased), self.max_slowdown)
        t = np.asarray(trajectory.t, dtype=np.float64)
        tau = np.concatenate([[t[0]], t[0] + np.cumsum(r * np.diff(t))])  # (T,) [s]
        fps = trajectory.fps
        # Enough frames to reach the last pose; the last output step covers what is left
        # of the stretched clock (a part of a frame: slower still).
        n_out = math.ceil(float(tau[-1] - tau[0]) * fps * (1 - 1e-12)) + 1
        t_out = tau[0] + np.arange(n_out) / fps
        t_src = np.minimum(t_out, tau[-1])
        hi = np.clip(np.searchsorted(tau, t_src, side="right"), 1, T - 1)
        lo = hi - 1
        w = np.clip((t_src - tau[lo]) / (tau[hi] - tau[lo]), 0.0, 1.0)
        q = trajectory.q[lo] * (1.0 - w)[:, None] + trajectory.q[hi] * w[:, None]
        nearest = np.where(w > 0.5, hi, lo)
        states = trajectory.hand_states
        if states is not None:
            states = (tuple(states[0][i] for i in nearest), tuple(states[1][i] for i in nearest))
        retimed = dataclasses.replace(
            trajectory,
            q=np.clip(q, robot.lower, robot.upper),
            t=t_out,
            residual=trajectory.residual[nearest],
            hand_states=states,
        )
        # What the capped stretch could not absorb is clamped.
        return self._clamp.apply(retimed, robot)

    def __repr__(self) -> str:
        return (
            f"RetimeLimits(scale={self.scale}, max_slowdown={self.max_slowdown}, "
            f"max_arm_speed_deg_s={self.max_arm_speed_deg_s:g})"
        )


class NoLimits(Filter):
    """``limits=none``: hands the trajectory on unchanged (violations are still counted)."""

    def apply(self, trajectory: RobotTrajectory, robot: RobotKinematics) -> RobotTrajectory:
        return trajectory


def _target(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


_CAP_RANGE = between(0.0, MAX_ARM_SPEED_BOUND, "[deg/s]; 0 = the robot's limits alone")


@ranges(
    scale=Range(0.0, 1.0, low_open=True, reason="fraction of the robot's limits"),
    max_arm_speed_deg_s=_CAP_RANGE,
)
@dataclass
class ClampLimitsConfig:
    """``limits=clamp``: the commands closest to the given ones within the velocity limits.

    Attributes:
        scale: fraction of the robot's velocity limits to respect, in (0, 1].
        max_arm_speed_deg_s: cap on every arm joint's speed [deg/s] on top of the robot's
            limits (the smaller wins); 0 = the robot's limits alone.
    """

    _target_: str = _target(ClampLimits)
    scale: float = 1.0
    max_arm_speed_deg_s: float = MAX_ARM_SPEED_DEG_S


@ranges(
    scale=Range(0.0, 1.0, low_open=True, reason="fraction of the robot's limits"),
    max_slowdown=between(1.0, 100.0, "largest stretch of time"),
    max_arm_speed_deg_s=_CAP_RANGE,
)
@dataclass
class RetimeLimitsConfig:
    """``limits=retime``: slow the timeline where the motion is too fast.

    Attributes:
        scale: fraction of the robot's velocity (and acceleration) limits, in (0, 1].
        max_slowdown: largest stretch of one interval, in [1, 100]; beyond it, clamp.
        max_arm_speed_deg_s: cap on every arm joint's speed [deg/s], as for ``clamp``.
    """

    _target_: str = _target(RetimeLimits)
    scale: float = 1.0
    max_slowdown: float = 10.0
    max_arm_speed_deg_s: float = MAX_ARM_SPEED_DEG_S


@dataclass
class NoLimitsConfig:
    """``limits=none``: no velocity conditioning (the validator still counts violations)."""

    _target_: str = _target(NoLimits)


def config_entries() -> list[ConfigEntry]:
    return [
        ConfigEntry(
            "limits",
            "clamp",
            ClampLimitsConfig,
            "least-squares clamp onto the joint velocity limits at the original timing",
        ),
        ConfigEntry(
            "limits",
            "retime",
            RetimeLimitsConfig,
            "slow the timeline where the motion is faster than the joint limits",
        ),
        ConfigEntry("limits", "none", NoLimitsConfig, "no velocity conditioning"),
    ]
