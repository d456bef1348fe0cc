"""The shared IK schedule: branch selection after stage 1."""

from __future__ import annotations

import numpy as np

from retarget_framework.ik.schedule import BRANCH_DISTINCT_RAD, branch_starts
from retarget_framework.robot_check import round_trip_targets
from retarget_plugins.solvers.pinocchio_solver import PinocchioSolver

# Two arms of two joints each: columns 0-1 left, 2-3 right.
SEED = 20261214
SIDE_MASK = np.array([[True, True, False, False], [False, False, True, True]])
Q_REF = np.zeros(4)


def _one_frame(q: list[list[float]], cost: list[list[float]], valid: list[bool] | None = None):
    qs = np.array(q, dtype=float)[None]
    costs = np.array(cost, dtype=float)[None]
    ok = np.ones(qs.shape[1], dtype=bool) if valid is None else np.array(valid)
    return qs, costs, ok[None]


def test_best_start_takes_each_arm_from_the_candidate_that_fits_it_best():
    # Candidate 0 fits the left arm best, candidate 1 the right arm.
    q, cost, valid = _one_frame(
        [[1.0, 1.0, 5.0, 5.0], [2.0, 2.0, 7.0, 7.0]], [[0.1, 0.9], [0.5, 0.2]]
    )
    starts, used = branch_starts(q, cost, valid, SIDE_MASK, Q_REF, 1, 1e-3)
    assert starts.shape == (1, 1, 4)
    np.testing.assert_array_equal(starts[0, 0], [1.0, 1.0, 7.0, 7.0])
    assert used.tolist() == [[True]]


def test_alternatives_are_close_in_cost_distinct_in_joints_and_paired_with_the_other_best():
    q, cost, valid = _one_frame(
        [
            [0.0, 0.0, 3.0, 3.0],  # left best, right best
            [0.0, BRANCH_DISTINCT_RAD / 2, 3.0, 3.0],  # left: same branch as the best
            [1.0, 0.0, 9.0, 9.0],  # left: a distinct branch within tolerance
            [2.0, 0.0, 8.0, 8.0],  # left: distinct but too costly; right: too costly
        ],
        [[0.0, 0.0], [1e-4, 0.5], [5e-4, 0.5], [1.0, 0.5]],
    )
    starts, used = branch_starts(q, cost, valid, SIDE_MASK, Q_REF, 2, 1e-3)
    assert starts.shape == (1, 3, 4)  # best, one left alternative, one right alternative
    assert used.tolist() == [[True, True, False]]
    np.testing.assert_array_equal(starts[0, 0], [0.0, 0.0, 3.0, 3.0])
    np.testing.assert_array_equal(starts[0, 1], [1.0, 0.0, 3.0, 3.0])


def test_invalid_candidates_are_never_chosen_and_a_frame_without_any_has_no_start():
    q, cost, valid = _one_frame(
        [[1.0, 1.0, 1.0, 1.0], [2.0, 2.0, 2.0, 2.0]], [[0.0, 0.0], [1.0, 1.0]], [False, True]
    )
    starts, used = branch_starts(q, cost, valid, SIDE_MASK, Q_REF, 2, 10.0)
    np.testing.assert_array_equal(starts[0, 0], [2.0, 2.0, 2.0, 2.0])
    assert used[0, 0] and not used[0, 1:].any()
    _, used = branch_starts(q, cost, np.zeros((1, 2), dtype=bool), SIDE_MASK, Q_REF, 1, 10.0)
    assert not used.any()


def test_more_branches_never_give_a_worse_final_cost(haier):
    """Branches only add starts for stages 2-4, so the per-frame choice's residual cannot
    grow (the selection across time may trade residual for continuity: not here)."""
    _, targets = round_trip_targets(haier, 16, SEED + 11)
    one = PinocchioSolver(workers=1, branches=1, continuity="none").solve(targets, haier)
    three = PinocchioSolver(workers=1, branches=3, branch_tolerance=1.0, continuity="none").solve(
        targets, haier
    )
    assert np.all(three.residual <= one.residual + 1e-9)
