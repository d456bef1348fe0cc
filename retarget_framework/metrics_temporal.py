"""Temporal-regularity and basic validity metrics of a command trajectory (paper Table III).

Per sequence, on the arm joints only (hand channels jump between calibrated presets by
design, so they would dominate every statistic without saying anything about the arms):

- max / P95 joint step: max / percentile 95 over ``t, j`` of ``|q[t+1, j] - q[t, j]|``
  [deg/frame];
- P95 / max second difference: percentile 95 / max over ``t, j`` of
  ``|q[t+1, j] - 2 q[t, j] + q[t-1, j]|`` [deg/frame²].

Both are per frame, so compare trajectories at the same frame rate (before resampling).
A statistic is NaN when it is undefined: fewer than 2 frames (steps) or 3 frames (second
differences), or no arm joints; :func:`temporal_nan_reasons` says why for the report.
"""

from __future__ import annotations

import numpy as np

from retarget_framework.errors import InputError
from retarget_framework.robot import LIMIT_TOLERANCE_RAD
from retarget_framework.types import FloatArray

SECOND_DIFF_PERCENTILE = 95.0  # [%] the "P95 2nd difference" of Table III

STEP_PERCENTILE = 95.0  # [%] temporal.p95_joint_step_deg
_STEP_KEYS = (
    "temporal.max_joint_step_deg_before",
    "temporal.max_joint_step_deg",
    "temporal.p95_joint_step_deg_before",
    "temporal.p95_joint_step_deg",
)
_SECOND_DIFF_KEYS = (
    "temporal.p95_second_diff_deg_before",
    "temporal.p95_second_diff_deg",
    "temporal.max_second_diff_deg_before",
    "temporal.max_second_diff_deg",
)


def _as_commands(name: str, q: FloatArray) -> FloatArray:
    q = np.asarray(q, dtype=np.float64)
    if q.ndim != 2:
        raise InputError(f"temporal metrics: {name} must have shape (T, C), got {q.shape}")
    return q


def _temporal_stats(q_arm: FloatArray) -> tuple[float, float, float, float]:
    """(max step [deg], P95 second difference [deg/frame²], max second difference,
    P95 step [deg])."""
    q_deg = np.degrees(q_arm)  # (T, A)
    nan = float("nan")
    if q_deg.shape[1] == 0:
        return nan, nan, nan, nan
    step = np.abs(np.diff(q_deg, axis=0))  # (T-1, A)
    max_step = float(step.max()) if step.size else nan
    p95_step = float(np.percentile(step, STEP_PERCENTILE)) if step.size else nan
    second = np.abs(q_deg[2:] - 2.0 * q_deg[1:-1] + q_deg[:-2])  # (T-2, A)
    if second.size == 0:
        return max_step, nan, nan, p95_step
    return (
        max_step,
        float(np.percentile(second, SECOND_DIFF_PERCENTILE)),
        float(second.max()),
        p95_step,
    )


def temporal_metrics(
    q_before: FloatArray, q_after: FloatArray, arm_slice: slice
) -> dict[str, float]:
    """Table III statistics of the arm commands before and after filtering.

    Args:
        q_before: (T, C) commands before the filter [rad].
        q_after: (T', C) commands after it [rad]; T' may differ from T.
        arm_slice: the arm joints' columns of the commands (``slice(0, robot.arm_dof)``).

    Returns:
        The eight ``temporal.*`` keys; ``*_before`` describe ``q_before``.
    """
    before = _temporal_stats(_as_commands("q_before", q_before)[:, arm_slice])
    after = _temporal_stats(_as_commands("q_after", q_after)[:, arm_slice])
    return {
        "temporal.max_joint_step_deg_before": before[0],
        "temporal.max_joint_step_deg": after[0],
        "temporal.p95_joint_step_deg_before": before[3],
        "temporal.p95_joint_step_deg": after[3],
        "temporal.p95_second_diff_deg_before": before[1],
        "temporal.p95_second_diff_deg": after[1],
        "temporal.max_second_diff_deg_before": before[2],
        "temporal.max_second_diff_deg": after[2],
    }


def temporal_nan_reasons(frames_before: int, frames_after: int, arm_joints: int) -> dict[str, str]:
    """Why each undefined ``temporal.*`` metric is NaN (for ``SequenceResult.nan_reasons``)."""
    reasons: dict[str, str] = {}
    if arm_joints == 0:
        for key in (*_STEP_KEYS, *_SECOND_DIFF_KEYS):
            reasons[key] = "the robot has no arm joints"
        return reasons
    for key in _STEP_KEYS:
        frames = frames_before if key.endswith("_before") else frames_after
        if frames < 2:
            reasons[key] = f"a joint step needs at least 2 frames; the sequence has {frames}"
    for key in _SECOND_DIFF_KEYS:
        frames = frames_before if key.endswith("_before") else frames_after
        if frames < 3:
            reasons[key] = f"a second difference needs at least 3 frames; the sequence has {frames}"
    return reasons


def validation_basic(q: FloatArray, lower: FloatArray, upper: FloatArray) -> dict[str, float]:
    """Finiteness and joint-limit violations of a command trajectory.

    Args:
        q: (T, C) commands [rad].
        lower, upper: (C,) command limits [rad].

    Returns:
        ``validation.finite``: 1.0 when every entry is finite, else 0.0;
        ``validation.joint_limit_violations``: number of (frame, command) entries more
        than :data:`~retarget_framework.robot.LIMIT_TOLERANCE_RAD` outside their limits
        (a non-finite entry counts as not finite, not as a violation).
    """
    q = _as_commands("q", q)
    lower = np.asarray(lower, dtype=np.float64)
    upper = np.asarray(upper, dtype=np.float64)
    C = q.shape[1]
    if lower.shape != (C,) or upper.shape != (C,):
        raise InputError(
            f"validation: limits have shapes {lower.shape} and {upper.shape}, "
            f"expected ({C},) to match q {q.shape}"
        )
    outside = (q < lower - LIMIT_TOLERANCE_RAD) | (q > upper + LIMIT_TOLERANCE_RAD)
    return {
        "validation.finite": 1.0 if bool(np.all(np.isfinite(q))) else 0.0,
        "validation.joint_limit_violations": int(np.count_nonzero(outside)),
    }


VELOCITY_SLACK = 1e-6  # relative slack before a step counts as faster than its limit


def validation_limits(
    q: FloatArray, t: FloatArray, velocity_limit: FloatArray, acceleration_limit: FloatArray
) -> tuple[dict[str, float], dict[str, str]]:
    """Joint velocity and acceleration limits of a command trajectory, by finite differences.

    Args:
        q: (T, C) commands [rad]; t: (T,) time stamps [s].
        velocity_limit, acceleration_limit: (C,) [rad/s], [rad/s²]; ``inf`` = none.

    Returns:
        (metrics, nan_reasons): ``validation.velocity_violations`` (number of (interval,
        command) pairs faster than the limit, with :data:`VELOCITY_SLACK`),
        ``validation.max_velocity_ratio`` (max |q̇| / limit over commands with a limit),
        ``validation.acceleration_violations`` (NaN when the robot states no acceleration
        limit), ``validation.max_acceleration_ratio``.
    """
    q = _as_commands("q", q)
    t = np.asarray(t, dtype=np.float64)
    nan = float("nan")
    metrics = {
        "validation.velocity_violations": nan,
        "validation.max_velocity_ratio": nan,
        "validation.acceleration_violations": nan,
        "validation.max_acceleration_ratio": nan,
    }
    reasons: dict[str, str] = {}
    v_lim = np.asarray(velocity_limit, dtype=np.float64)
    a_lim = np.asarray(acceleration_limit, dtype=np.float64)
    if q.shape[0] < 2:
        for key in metrics:
            reasons[key] = f"a velocity needs at least 2 frames; the trajectory has {q.shape[0]}"
        return metrics, reasons
    dt = np.diff(t)  # (T-1,)
    velocity = np.abs(np.diff(q, axis=0)) / dt[:, None]  # (T-1, C) [rad/s]
    limited = np.isfinite(v_lim)
    if limited.any():
        ratio = velocity[:, limited] / v_lim[limited]
        metrics["validation.velocity_violations"] = int(
            np.count_nonzero(ratio > 1 + VELOCITY_SLACK)
        )
        metrics["validation.max_velocity_ratio"] = float(ratio.max())
    else:
        for key in ("validation.velocity_violations", "validation.max_velocity_ratio"):
            reasons[key] = "the robot's URDF states no joint velocity limit"
    accelerated = np.isfinite(a_lim)
    if not accelerated.any():
        for key in ("validation.acceleration_violations", "validation.max_acceleration_ratio"):
            reasons[key] = "the robot plugin states no acceleration limit"
    elif q.shape[0] < 3:
        for key in ("validation.acceleration_violations", "validation.max_acceleration_ratio"):
            reasons[key] = f"an acceleration needs 3 frames; the trajectory has {q.shape[0]}"
    else:
        qd = np.diff(q, axis=0) / dt[:, None]
        acc = np.abs(np.diff(qd, axis=0)) / (0.5 * (dt[1:] + dt[:-1]))[:, None]
        ratio = acc[:, accelerated] / a_lim[accelerated]
        metrics["validation.acceleration_violations"] = int(
            np.count_nonzero(ratio > 1 + VELOCITY_SLACK)
        )
        metrics["validation.max_acceleration_ratio"] = float(ratio.max())
    return metrics, reasons
