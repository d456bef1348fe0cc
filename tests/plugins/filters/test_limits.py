"""Joint velocity limits: the least-squares clamp, the retiming, and their options."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from hydra.utils import instantiate
from omegaconf import OmegaConf
from scipy.optimize import minimize

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.metrics_temporal import validation_limits
from retarget_framework.types import RobotTrajectory
from retarget_plugins.filters.limits import (
    ClampLimits,
    NoLimits,
    RetimeLimits,
    config_entries,
    project_steps,
    slowdown,
)

NAMES = ("arm_a", "arm_b", "hand_a")
LOWER = np.array([-2.0, -2.0, 0.0])
UPPER = np.array([2.0, 2.0, 1.5])
VELOCITY = np.array([3.0, 1.5, 6.0])  # [rad/s]
FPS = 30.0


def _robot(acceleration: np.ndarray | None = None) -> Any:
    """Stand-in exposing what the limits stages read from RobotKinematics."""
    return SimpleNamespace(
        command_names=NAMES,
        arm_dof=2,
        lower=LOWER,
        upper=UPPER,
        velocity_limit=VELOCITY,
        acceleration_limit=np.full(3, np.inf) if acceleration is None else acceleration,
    )


def _trajectory(q: np.ndarray, fps: float = FPS) -> RobotTrajectory:
    T = q.shape[0]
    return RobotTrajectory(
        sequence="toy",
        q=q,
        names=NAMES,
        fps=fps,
        t=np.arange(T) / fps,
        residual=np.arange(T, dtype=np.float64),
        hand_states=(tuple(f"L{i}" for i in range(T)), tuple(f"R{i}" for i in range(T))),
    )


def _jumpy(rng: np.random.Generator, T: int = 60) -> np.ndarray:
    """Smooth motion within the limits plus two jumps no arm could follow."""
    t = np.arange(T) / FPS
    q = np.stack([0.3 * np.sin(2 * t), 0.2 * np.cos(3 * t), 0.7 + 0.1 * np.sin(t)], axis=1)
    q[T // 3 :, 0] += 1.2  # 1.2 rad in one frame: 36 rad/s
    q[2 * T // 3 :, 1] -= 0.9
    q[T // 2 :, 2] = 1.45
    return np.clip(q + 0.01 * rng.standard_normal(q.shape), LOWER, UPPER)


def _steps_ok(q: np.ndarray, fps: float = FPS) -> bool:
    return bool(np.all(np.abs(np.diff(q, axis=0)) <= VELOCITY / fps * (1 + 1e-9)))


def test_projection_matches_a_generic_qp_solver(rng: np.random.Generator) -> None:
    """The ADMM projection is the least-squares optimum (checked against SLSQP)."""
    q = np.cumsum(rng.normal(0.0, 0.3, size=(25, 1)), axis=0)
    bound = np.full((24, 1), 0.1)
    x = project_steps(q, bound)
    cons = [{"type": "ineq", "fun": lambda y, t=t: 0.1 - (y[t + 1] - y[t])} for t in range(24)] + [
        {"type": "ineq", "fun": lambda y, t=t: 0.1 + (y[t + 1] - y[t])} for t in range(24)
    ]
    reference = minimize(
        lambda y: np.sum((y - q[:, 0]) ** 2),
        np.zeros(25) + q.mean(),
        jac=lambda y: 2 * (y - q[:, 0]),
        constraints=cons,
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    )
    assert reference.success
    np.testing.assert_allclose(x[:, 0], reference.x, atol=1e-6)
    assert np.all(np.abs(np.diff(x[:, 0])) <= 0.1 + 1e-12)


def test_projection_keeps_feasible_columns_bit_for_bit(rng: np.random.Generator) -> None:
    q = _jumpy(rng)
    bound = np.tile(VELOCITY / FPS, (q.shape[0] - 1, 1))
    x = project_steps(q, bound)
    assert _steps_ok(x)
    # Column 2 (the hand) jumps 0.75 rad: projected. A column within its limits is not.
    smooth = q.copy()
    smooth[:, 1] = 0.01 * np.arange(q.shape[0])
    y = project_steps(smooth, bound)
    np.testing.assert_array_equal(y[:, 1], smooth[:, 1])


def test_clamp_respects_velocity_and_position_limits(rng: np.random.Generator) -> None:
    q = _jumpy(rng)
    out = ClampLimits().apply(_trajectory(q), _robot())
    assert _steps_ok(out.q)
    assert np.all(out.q >= LOWER) and np.all(out.q <= UPPER)
    # Never outside the range the commands already spanned (so no limit is approached).
    assert np.all(out.q >= q.min(axis=0) - 1e-12) and np.all(out.q <= q.max(axis=0) + 1e-12)
    # The jump becomes a ramp centred on it: half the motion before, half after.
    T = q.shape[0]
    assert out.q[T // 3 - 1, 0] > q[T // 3 - 1, 0] + 0.3
    assert out.q[T // 3, 0] < q[T // 3, 0] - 0.3
    # Timing, names and hand states are untouched.
    np.testing.assert_array_equal(out.t, np.arange(T) / FPS)
    assert out.hand_states == _trajectory(q).hand_states
    metrics, _ = validation_limits(out.q, out.t, VELOCITY, np.full(3, np.inf))
    assert metrics["validation.velocity_violations"] == 0
    assert metrics["validation.max_velocity_ratio"] == pytest.approx(1.0, abs=1e-6)


def test_clamp_with_scale_is_stricter(rng: np.random.Generator) -> None:
    out = ClampLimits(scale=0.5).apply(_trajectory(_jumpy(rng)), _robot())
    assert np.all(np.abs(np.diff(out.q, axis=0)) <= 0.5 * VELOCITY / FPS * (1 + 1e-9))


def test_arm_speed_cap_binds_on_the_arms_only(rng: np.random.Generator) -> None:
    # 60°/s is below both arm limits (3.0 and 1.5 rad/s): the arms are held to it, the
    # hand joint keeps its own 6 rad/s; 0 switches the cap off (the robot's limits alone).
    q = _jumpy(rng)
    cap = np.deg2rad(60.0) / FPS
    out = ClampLimits(max_arm_speed_deg_s=60.0).apply(_trajectory(q), _robot())
    steps = np.abs(np.diff(out.q, axis=0))
    assert np.all(steps[:, :2] <= cap * (1 + 1e-9))
    assert steps[:, :2].max() == pytest.approx(cap, rel=1e-6)  # it binds
    assert steps[:, 2].max() > 2 * cap  # the hand is not capped
    assert _steps_ok(out.q)
    uncapped = ClampLimits(max_arm_speed_deg_s=0.0).apply(_trajectory(q), _robot())
    np.testing.assert_array_equal(
        uncapped.q, ClampLimits(max_arm_speed_deg_s=1e4).apply(_trajectory(q), _robot()).q
    )
    assert np.abs(np.diff(uncapped.q[:, 0])).max() == pytest.approx(VELOCITY[0] / FPS, rel=1e-6)
    retimed = RetimeLimits(max_slowdown=100.0, max_arm_speed_deg_s=60.0).apply(
        _trajectory(q), _robot()
    )
    assert np.all(np.abs(np.diff(retimed.q[:, :2], axis=0)) <= cap * (1 + 1e-9))
    assert retimed.frames > q.shape[0]


def test_retime_keeps_the_path_and_respects_the_limits(rng: np.random.Generator) -> None:
    q = _jumpy(rng)
    # A 1.2 rad jump on a 0.1 rad/frame joint needs a 12x stretch: allowed here, so the
    # path is kept exactly (beyond max_slowdown the remainder would be clamped).
    out = RetimeLimits(max_slowdown=20.0).apply(_trajectory(q), _robot())
    assert out.frames > q.shape[0]  # slower: more frames at the same rate
    assert out.fps == FPS
    np.testing.assert_allclose(np.diff(out.t), 1 / FPS)
    assert _steps_ok(out.q)
    # Every output sample lies on the input path (the polyline through the frames).
    seg = np.diff(q, axis=0)
    for x in out.q[:: max(1, out.frames // 40)]:
        w = np.clip(np.einsum("tj,tj->t", x - q[:-1], seg) / np.einsum("tj,tj->t", seg, seg), 0, 1)
        gap = np.linalg.norm(q[:-1] + w[:, None] * seg - x, axis=1).min()
        assert gap < 1e-9
    np.testing.assert_allclose(out.q[0], q[0], atol=1e-15)
    np.testing.assert_allclose(out.q[-1], q[-1], atol=1e-9)  # the whole path, to its end


def test_retime_leaves_a_slow_trajectory_alone() -> None:
    q = np.tile(np.linspace(0.0, 0.1, 30)[:, None], (1, 3))
    q[:, 2] += 0.5
    traj = _trajectory(q)
    assert RetimeLimits().apply(traj, _robot()) is traj


def test_retime_honours_acceleration_limits() -> None:
    # A velocity reversal: within the velocity limit, far beyond a 5 rad/s² acceleration.
    q = np.zeros((40, 3))
    q[:, 0] = 0.09 * np.minimum(np.arange(40), 40 - np.arange(40)) / 2
    q[:, 2] = 0.5
    robot = _robot(acceleration=np.array([5.0, np.inf, np.inf]))
    r = slowdown(_trajectory(q), robot, 1.0)
    assert r.max() > 1.0
    out = RetimeLimits(max_slowdown=100.0).apply(_trajectory(q), robot)
    metrics, _ = validation_limits(out.q, out.t, VELOCITY, robot.acceleration_limit)
    before, _ = validation_limits(q, np.arange(40) / FPS, VELOCITY, robot.acceleration_limit)
    assert before["validation.acceleration_violations"] > 0
    assert (
        metrics["validation.max_acceleration_ratio"] < before["validation.max_acceleration_ratio"]
    )


def test_none_hands_on_unchanged(rng: np.random.Generator) -> None:
    traj = _trajectory(_jumpy(rng))
    assert NoLimits().apply(traj, _robot()) is traj


def test_validation_limits_counts_analytically() -> None:
    q = np.zeros((4, 3))
    q[2:, 0] = 0.2  # 6 rad/s on a 3 rad/s joint: one violating interval, ratio 2
    t = np.arange(4) / FPS
    metrics, reasons = validation_limits(q, t, VELOCITY, np.full(3, np.inf))
    assert metrics["validation.velocity_violations"] == 1
    assert metrics["validation.max_velocity_ratio"] == pytest.approx(2.0)
    assert np.isnan(metrics["validation.acceleration_violations"])
    assert "acceleration" in reasons["validation.acceleration_violations"]
    metrics, _ = validation_limits(q, t, VELOCITY, np.array([100.0, np.inf, np.inf]))
    # q̇ = 0, 6, 0 rad/s: q̈ = ±180 rad/s² against 100.
    assert metrics["validation.acceleration_violations"] == 2
    assert metrics["validation.max_acceleration_ratio"] == pytest.approx(1.8)


def test_non_finite_commands_are_refused() -> None:
    q = np.zeros((5, 3))
    q[3, 1] = np.nan
    with pytest.raises(InputError, match="frame 3 \\(arm_b\\)"):
        ClampLimits().apply(_trajectory(q), _robot())


@pytest.mark.parametrize(
    ("cls", "kwargs", "message"),
    [
        (ClampLimits, {"scale": 0.0}, "limits.scale"),
        (ClampLimits, {"scale": 1.5}, "limits.scale"),
        (ClampLimits, {"scale": "fast"}, "limits.scale"),
        (RetimeLimits, {"max_slowdown": 0.5}, "limits.max_slowdown"),
        (RetimeLimits, {"max_slowdown": 1e6}, "limits.max_slowdown"),
        (ClampLimits, {"max_arm_speed_deg_s": -1.0}, "limits.max_arm_speed_deg_s"),
        (ClampLimits, {"max_arm_speed_deg_s": "fast"}, "limits.max_arm_speed_deg_s"),
        (RetimeLimits, {"max_arm_speed_deg_s": float("inf")}, "limits.max_arm_speed_deg_s"),
    ],
)
def test_bad_options_name_the_option(cls: type, kwargs: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        cls(**kwargs)


def test_entries_build_their_stages() -> None:
    built = {
        e.name: instantiate(OmegaConf.structured(e.node))
        for e in config_entries()
        if e.group == "limits"
    }
    assert isinstance(built["clamp"], ClampLimits)
    assert isinstance(built["retime"], RetimeLimits)
    assert isinstance(built["none"], NoLimits)


def test_a_run_guarantees_the_limits_and_strict_refuses_an_unsafe_one(tmp_path) -> None:
    """End to end on a demo sequence whose arms move faster than the S01's 4 rad/s: the
    default run writes a trajectory within the velocity limits; with limits=none the
    violation is counted, printed at the end and in report.md, and validator.strict=true
    makes that run exit non-zero (its results still written)."""
    import json
    import subprocess

    from cli_commands import FAST, RETARGET

    base = [*RETARGET, *FAST, "observer.sequence=hands_above_frame", "solver.continuity=none"]
    done = subprocess.run([*base, f"output.dir={tmp_path}/safe"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    m = json.loads((tmp_path / "safe/summary.json").read_text())["sequences"]["hands_above_frame"]
    assert m["validation.velocity_violations"] == 0
    assert m["validation.max_velocity_ratio"] <= 1 + 1e-6
    assert m["validation.joint_limit_violations"] == 0
    unsafe = [*base, "limits=none", "validator.strict=true", f"output.dir={tmp_path}/unsafe"]
    done = subprocess.run(unsafe, capture_output=True, text=True)
    assert done.returncode == 3
    assert "UNSAFE" in done.stderr and "validation.velocity_violations" in done.stderr
    summary = json.loads((tmp_path / "unsafe/summary.json").read_text())
    assert summary["sequences"]["hands_above_frame"]["validation.velocity_violations"] > 0
    assert "hands_above_frame" in summary["unsafe"]
    report = next((tmp_path / "unsafe").glob("*/report.md")).read_text()
    assert "UNSAFE" in report


def test_a_retimed_run_reports_the_steps_it_writes(tmp_path) -> None:
    """limits=retime writes a longer trajectory within the limits; its temporal metrics
    describe those commands (they described the unretimed path before: 55.8°/frame here,
    where the commands written step at most 7.64°), while its fidelity is that of the
    path."""
    import json
    import subprocess

    from cli_commands import FAST, RETARGET

    base = [*RETARGET, *FAST, "observer.sequence=hands_above_frame", "solver.continuity=none"]
    done = subprocess.run(
        [*base, "limits=retime", "limits.max_slowdown=100", f"output.dir={tmp_path}"],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    folder = next(tmp_path.glob("*/trajectory.npz")).parent
    m = json.loads((folder / "metrics.json").read_text())
    written = np.load(folder / "trajectory.npz")
    steps = np.degrees(np.abs(np.diff(written["q"][:, :14], axis=0)))
    assert m["limits.retimed_duration_s"] > (m["frames"] - 1) / 30.0
    assert m["temporal.max_joint_step_deg"] == pytest.approx(steps.max(), abs=1e-9)
    assert m["temporal.p95_joint_step_deg"] == pytest.approx(np.percentile(steps, 95), abs=1e-9)
    assert m["validation.velocity_violations"] == 0
