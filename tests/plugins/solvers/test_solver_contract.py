"""The contract every installed IK solver keeps, parametrised over the registered entries of
the ``solver`` group (an installed solver plugin adds its cases with no edit here).

Targets read off the robot's own forward kinematics are recovered within the joint limits
(on the S01 and on every installed robot); unreachable targets leave the limits intact; an
inactive arm holds the reference; a frame with non-finite targets falls back to the
reference, flagged, without changing the others; the same input gives the same output
whoever solves it and however many workers share it; the per-frame choice is the
continuity's first candidate; and the options are checked with messages that name them.
Solver-specific behaviour stays beside its solver (``test_placo_solver.py``,
``test_batched.py``).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hydra.utils import get_class
from solver_cases import (
    ROUND_TRIP_FRAMES,
    ROUND_TRIP_SEED,
    RoundTrip,
    assert_round_trip,
    assert_within_limits,
    round_trip_targets,
    unreachable_targets,
)

from retarget_framework import robot_check
from retarget_framework.errors import ConfigError
from retarget_framework.ik.parallel import ChunkedIKSolver
from retarget_framework.plugins import complete_options, options, registered_entries
from retarget_framework.robot import LIMIT_TOLERANCE_RAD, RobotKinematics
from retarget_framework.stages import IKSolver
from retarget_framework.types import RIGHT, GeometricTargets, IKResult

SOLVERS = options("solver")
ROBOT_FRAMES = 12  # per robot and solver: the G1 with Placo costs ~1 s per frame here
ROBOT_SEED = 20261215
ROBOT_TOLERANCE_DEG = 1.0  # recovered upper arm, forearm and palm on every frame [deg]


def solver_type(name: str) -> type[IKSolver]:
    """The class the registered ``solver`` entry ``name`` builds."""
    (entry,) = [
        r.entry for r in registered_entries() if r.entry.group == "solver" and r.entry.name == name
    ]
    return get_class(entry.node._target_)


def make(name: str, **options: object) -> Any:
    """The solver ``name`` with ``options`` (what ``solver.<option>=`` overrides set)."""
    return solver_type(name)(**options)


@pytest.fixture(scope="module")
def round_trips(haier) -> tuple[RoundTrip, Callable[[str], IKResult]]:
    """One FK round trip of the S01, and each solver's solution of it (solved once)."""
    case = round_trip_targets(haier, ROUND_TRIP_FRAMES, ROUND_TRIP_SEED)
    solved: dict[str, IKResult] = {}

    def solution(name: str) -> IKResult:
        if name not in solved:
            solved[name] = make(name).solve(case.targets, haier)
        return solved[name]

    return case, solution


@pytest.mark.parametrize("solver", SOLVERS)
def test_the_result_has_one_row_per_frame(haier, round_trips, solver):
    case, solution = round_trips
    result = solution(solver)
    T, A = case.targets.frames, haier.arm_dof
    assert isinstance(result, IKResult)
    assert result.q_arms.shape == (T, A) and result.q_arms.dtype == np.float64
    assert result.residual.shape == (T,) and result.converged.shape == (T,)
    assert result.converged.dtype == bool
    if result.stage_residuals is not None:
        assert result.stage_residuals.shape == (T, 4)
    if result.fallback is not None:
        assert result.fallback.shape == (T,) and not result.fallback.any()


@pytest.mark.parametrize("solver", SOLVERS)
def test_round_trip_recovers_directions_and_palm(haier, round_trips, solver):
    case, solution = round_trips
    assert_round_trip(haier, case, solution(solver))


@pytest.mark.parametrize("solver", SOLVERS)
def test_round_trip_respects_limits(haier, round_trips, solver):
    _, solution = round_trips
    assert_within_limits(haier, solution(solver))


@functools.cache
def _kinematics(robot: str) -> RobotKinematics:
    return robot_check.load_robot(robot).kinematics


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("robot", complete_options("robot"))
def test_round_trip_on_every_installed_robot(robot: str, solver: str) -> None:
    """Installing a robot plugin (e.g. ``pip install -e plugins/robots/g1``) adds its cases."""
    kin = _kinematics(robot)
    q_true, targets = robot_check.round_trip_targets(kin, ROBOT_FRAMES, ROBOT_SEED)
    ik = robot_check.instantiate_entry(
        "solver", solver, {"candidates": robot_check.ROUND_TRIP_CANDIDATES}
    )
    q = ik.solve(targets, kin).q_arms
    assert np.all(np.isfinite(q))
    assert np.all(q >= kin.arm_lower - LIMIT_TOLERANCE_RAD)
    assert np.all(q <= kin.arm_upper + LIMIT_TOLERANCE_RAD)
    for name, err in robot_check.round_trip_errors_deg(kin, q_true, q).items():
        worst = err.max(axis=1)
        bad = np.flatnonzero(worst > ROBOT_TOLERANCE_DEG)
        assert bad.size == 0, (
            f"{robot}/{solver}: {name} off by more than {ROBOT_TOLERANCE_DEG}° at frames "
            f"{bad.tolist()}: {np.round(worst[bad], 3).tolist()}°"
        )


@pytest.mark.parametrize("solver", SOLVERS)
def test_unreachable_targets_respect_limits(haier, solver):
    result = make(solver, candidates=2).solve(unreachable_targets(haier, 20, 3), haier)
    assert_within_limits(haier, result)
    assert np.all(np.isfinite(result.residual))


@pytest.mark.parametrize("solver", SOLVERS)
def test_unilateral_targets_hold_the_inactive_arm_at_the_reference(haier, solver):
    case = round_trip_targets(haier, 10, ROUND_TRIP_SEED + 1, active=(True, False))
    result = make(solver).solve(case.targets, haier)
    q_ref = haier.reference_commands[: haier.arm_dof]
    right = haier.arm_slice(RIGHT)
    assert np.array_equal(result.q_arms[:, right], np.broadcast_to(q_ref[right], (10, 7)))
    assert_within_limits(haier, result)


@pytest.fixture(scope="module")
def demo_targets() -> tuple[GeometricTargets, RobotKinematics]:
    """Real targets of frames 40-45 of the demo's ``person`` (both arms move)."""
    from retarget_framework.api import Retargeter

    overrides = [
        "+robot=haier_s01",
        "+solver=batched",
        "reconstruction=framewise",
        "repair=none",
        "progress=false",
    ]
    with Retargeter(overrides) as rt:
        observations = rt.observe("person").frames_slice(40, 46)
        return rt.targets(rt.reconstruct(observations)), rt.robot


@pytest.mark.parametrize("solver", SOLVERS)
def test_non_finite_targets_fall_back_to_the_reference_and_are_flagged(demo_targets, solver):
    targets, robot = demo_targets
    assert targets.active.all()
    ik = make(solver, workers=1, candidates=2, library_size=256)
    clean = ik.solve(targets, robot)
    upper = targets.upper_arm_dir_robot.copy()
    upper[2] = np.nan  # a degenerate frame
    result = ik.solve(dataclasses.replace(targets, upper_arm_dir_robot=upper), robot)
    assert isinstance(result, IKResult) and result.fallback is not None
    assert result.fallback.tolist() == [False, False, True, False, False, False]
    assert not result.converged[2] and np.isnan(result.residual[2])
    np.testing.assert_array_equal(result.q_arms[2], robot.reference_commands[: robot.arm_dof])
    # The other frames are solved exactly as without the bad frame (frames are independent).
    keep = [0, 1, 3, 4, 5]
    np.testing.assert_array_equal(result.q_arms[keep], clean.q_arms[keep])
    assert clean.fallback is not None and not clean.fallback.any()


@pytest.mark.parametrize("solver", SOLVERS)
def test_same_input_gives_identical_output(haier, solver):
    """Whether the solver is used again or a new one is made."""
    targets = round_trip_targets(haier, 8, ROUND_TRIP_SEED + 2).targets
    ik = make(solver)
    first = ik.solve(targets, haier)
    for other in (ik.solve(targets, haier), make(solver).solve(targets, haier)):
        assert np.array_equal(first.q_arms, other.q_arms)
        assert np.array_equal(first.residual, other.residual)


@pytest.mark.parametrize("solver", SOLVERS)
def test_two_workers_give_the_same_result_as_one(haier, solver):
    targets = round_trip_targets(haier, 12, ROUND_TRIP_SEED + 4).targets
    one = make(solver, workers=1, candidates=3).solve(targets, haier)
    two = make(solver, workers=2, candidates=3)
    try:
        parallel = two.solve(targets, haier)
    finally:
        two.close()
    assert np.array_equal(one.q_arms, parallel.q_arms)
    assert np.array_equal(one.residual, parallel.residual)
    assert np.array_equal(one.converged, parallel.converged)
    assert np.array_equal(one.stage_residuals, parallel.stage_residuals, equal_nan=True)


@pytest.mark.parametrize("solver", SOLVERS)
def test_automatic_workers_use_one_process_for_short_sequences(solver):
    ik = make(solver)
    assert isinstance(ik, ChunkedIKSolver)
    assert ik.config.workers == 0
    assert ik.workers_for(ik.min_frames_per_worker - 1) == 1
    assert make(solver, workers=2).workers_for(1) == 1


@pytest.mark.parametrize("solver", SOLVERS)
def test_the_per_frame_choice_is_the_first_candidate_and_none_reproduces_it(haier, solver):
    """Entry 0 of every frame's candidates is the per-frame result (the paper's);
    ``continuity=none`` returns it, and the selection across time picks a candidate."""
    _, targets = robot_check.round_trip_targets(haier, 6, 3)
    none = make(solver, workers=1, continuity="none").solve(targets, haier)
    assert none.candidates is not None
    assert np.array_equal(none.candidates.q_arms[:, 0], none.q_arms)
    viterbi = make(solver, workers=1).solve(targets, haier)
    assert viterbi.candidates is not None
    picked = viterbi.q_arms[:, None, :]
    gap = np.abs(viterbi.candidates.q_arms - picked)
    dist = np.where(np.isfinite(gap).all(axis=2), gap.max(axis=2, initial=0.0), np.inf)
    assert np.all(dist.min(axis=1) < 1e-12), "every choice is one of the candidates"


@pytest.mark.parametrize("solver", SOLVERS)
def test_the_registered_entry_builds_the_solver_and_takes_shared_options(solver):
    (entry,) = [r.entry for r in registered_entries() if r.entry.name == solver]
    assert entry.group == "solver"
    cls = solver_type(solver)
    assert issubclass(cls, IKSolver)
    assert entry.node()._target_ == f"{cls.__module__}.{cls.__qualname__}"
    ik = make(solver, max_iterations=5, weights={"palm": 0.5})
    assert ik.config.max_iterations == 5
    assert ik.config.weights.palm == 0.5
    assert repr(ik).startswith(f"{cls.__name__}(")
    assert repr(make(solver, max_iterations=3)).startswith(f"{cls.__name__}(")


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        ("nonsense", 1, "unknown solver option"),
        ("workers", -1, "solver.workers must be >= 0"),
        ("branches", 0, "solver.branches must be >= 1"),
        ("branch_tolerance", -1.0, "solver.branch_tolerance must be >= 0"),
        ("screen_tolerance", float("nan"), "solver.screen_tolerance must be >= 0"),
    ],
)
def test_a_bad_option_is_refused_naming_it(solver, option, value, message):
    with pytest.raises(ConfigError, match=message):
        make(solver, **{option: value})
