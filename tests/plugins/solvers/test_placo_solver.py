"""The ``placo`` solver: round trip, limits, unilateral frames, determinism, its tasks."""

from __future__ import annotations

import numpy as np
import pytest
from solver_cases import (
    ROUND_TRIP_FRAMES,
    ROUND_TRIP_SEED,
    assert_round_trip,
    assert_within_limits,
    round_trip_targets,
    unreachable_targets,
)

from retarget_framework.errors import ConfigError
from retarget_framework.ik.schedule import plan_stages
from retarget_framework.objective import FrameObjective
from retarget_framework.objective_terms import frame_targets
from retarget_framework.types import RIGHT
from retarget_plugins.solvers import retarget_framework_register
from retarget_plugins.solvers.placo_solver import PlacoSolver, PlacoSolverConfig


@pytest.fixture(scope="module")
def round_trip(haier):
    case = round_trip_targets(haier, ROUND_TRIP_FRAMES, ROUND_TRIP_SEED)
    return case, PlacoSolver().solve(case.targets, haier)


def test_round_trip_recovers_directions_and_palm(haier, round_trip):
    case, result = round_trip
    assert_round_trip(haier, case, result)


def test_round_trip_respects_limits(haier, round_trip):
    assert_within_limits(haier, round_trip[1])


def test_unreachable_targets_respect_limits(haier):
    result = PlacoSolver(candidates=2).solve(unreachable_targets(haier, 20, 3), haier)
    assert_within_limits(haier, result)
    assert np.all(np.isfinite(result.residual))


def test_unilateral_targets_hold_the_inactive_arm_at_the_reference(haier):
    case = round_trip_targets(haier, 10, ROUND_TRIP_SEED + 1, active=(True, False))
    result = PlacoSolver().solve(case.targets, haier)
    q_ref = haier.reference_commands[: haier.arm_dof]
    right = haier.arm_slice(RIGHT)
    assert np.array_equal(result.q_arms[:, right], np.broadcast_to(q_ref[right], (10, 7)))
    assert_within_limits(haier, result)


def test_same_input_gives_identical_output(haier):
    targets = round_trip_targets(haier, 8, ROUND_TRIP_SEED + 2).targets
    solver = PlacoSolver()
    first = solver.solve(targets, haier).q_arms
    again = solver.solve(targets, haier).q_arms
    fresh = PlacoSolver().solve(targets, haier).q_arms
    assert np.array_equal(first, again)
    assert np.array_equal(first, fresh)


def test_each_stage_lowers_the_shared_objective(haier):
    """Placo's task weights mirror the objective: a stage never raises the objective."""
    case = round_trip_targets(haier, 5, ROUND_TRIP_SEED + 3)
    solver = PlacoSolver()
    solver.prepare(haier)
    objective = FrameObjective(haier, solver.config.weights)
    for t in range(case.targets.frames):
        ft = frame_targets(case.targets, t)
        q = haier.reference_commands[: haier.arm_dof].copy()
        for stage in plan_stages(objective, ft, bilateral=True):
            before, _ = objective.evaluate(
                q, ft, stage.terms, stage.free, objective.q_anchor, jacobians=False
            )
            q_new, _ = solver.run_stage(objective, q, ft, stage)
            after, _ = objective.evaluate(
                q_new, ft, stage.terms, stage.free, objective.q_anchor, jacobians=False
            )
            assert after @ after <= before @ before
            assert np.array_equal(q_new[~stage.free], q[~stage.free])
            q = q_new


def test_config_is_registered_and_overridable():
    entries = {e.name: e for e in retarget_framework_register()}
    assert entries["placo"].node is PlacoSolverConfig
    assert PlacoSolverConfig()._target_ == "retarget_plugins.solvers.placo_solver.PlacoSolver"
    solver = PlacoSolver(max_iterations=5, weights={"palm": 0.5}, dt=0.02)
    assert solver.config.max_iterations == 5
    assert solver.config.weights.palm == 0.5
    assert "PlacoSolver(" in repr(solver)
    with pytest.raises(ConfigError, match="unknown solver option"):
        PlacoSolver(nonsense=1)
    with pytest.raises(ConfigError, match="damping"):
        PlacoSolver(damping=0.0)
