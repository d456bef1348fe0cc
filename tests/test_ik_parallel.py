"""The frame-chunk worker pool: kept across sequences, replaced when the settings change."""

from __future__ import annotations

import copy

import numpy as np

from retarget_framework.robot_check import round_trip_targets
from retarget_plugins.solvers.pinocchio_solver import PinocchioSolver

SEED = 20261214


def test_the_worker_pool_is_reused_and_replaced_when_the_settings_change(haier):
    _, targets = round_trip_targets(haier, 8, SEED + 12)
    solver = PinocchioSolver(workers=2, candidates=2)
    try:
        first = solver.solve(targets, haier)
        pool = solver.pool
        assert pool is not None
        again = solver.solve(targets, haier)
        assert solver.pool is pool, "a second sequence must reuse the forked workers"
        assert np.array_equal(first.q_arms, again.q_arms)
        solver.config.candidates = 3
        solver.solve(targets, haier)
        assert solver.pool is not pool, "workers forked with other settings are not reused"
        assert copy.copy(solver).pool is None, "copies must not share the workers"
    finally:
        solver.close()
    assert solver.pool is None
