"""The ``placo`` solver's own tasks: each stage lowers the shared objective; its options.

The contract every solver keeps (round trip, limits, determinism, workers, options) is
``test_solver_contract.py``.
"""

from __future__ import annotations

import numpy as np
import pytest
from solver_cases import ROUND_TRIP_SEED, round_trip_targets

from retarget_framework.errors import ConfigError
from retarget_framework.ik.schedule import plan_stages
from retarget_framework.objective import FrameObjective
from retarget_framework.objective_terms import frame_targets
from retarget_plugins.solvers import retarget_framework_register
from retarget_plugins.solvers.placo_solver import PlacoSolver, PlacoSolverConfig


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


def test_config_is_registered_and_its_own_options_overridable():
    entries = {e.name: e for e in retarget_framework_register()}
    assert entries["placo"].node is PlacoSolverConfig
    assert PlacoSolverConfig()._target_ == "retarget_plugins.solvers.placo_solver.PlacoSolver"
    assert PlacoSolver(dt=0.02).config.dt == 0.02
    with pytest.raises(ConfigError, match="damping"):
        PlacoSolver(damping=0.0)
