"""The ``pinocchio`` solver and the shared objective: Jacobians, round trip, limits."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from solver_cases import (
    ROUND_TRIP_FRAMES,
    ROUND_TRIP_SEED,
    assert_round_trip,
    assert_within_limits,
    round_trip_targets,
    unreachable_targets,
)

from retarget_framework.objective import FrameObjective
from retarget_framework.objective_terms import ALL_TERMS, FrameTargets, ObjectiveWeights
from retarget_framework.types import N_HANDS, RIGHT
from retarget_plugins.solvers.pinocchio_solver import PinocchioSolver

FD_STEP_RAD = 1e-6  # central-difference step [rad]
FD_TOLERANCE = 1e-5  # |analytic - numeric| per Jacobian entry
FD_CONFIGURATIONS = 25
MIN_SIN_FOR_FD = 0.05  # keep flexion/bend and the palm log away from their singular points


def random_frame_targets(rng: np.random.Generator) -> FrameTargets:
    def unit(n: int) -> np.ndarray:
        v = rng.normal(size=(n, 3))
        return v / np.linalg.norm(v, axis=-1, keepdims=True)

    return FrameTargets(
        active=np.ones(N_HANDS, dtype=bool),
        palm_rotation=Rotation.random(N_HANDS, random_state=int(rng.integers(1 << 31))).as_matrix(),
        palm_weight=rng.uniform(0.5, 1.0, N_HANDS),
        upper_arm=unit(N_HANDS),
        forearm=unit(N_HANDS),
        flexion=rng.uniform(0.2, 2.0, N_HANDS),
        bend_dir=unit(N_HANDS),
        bend_weight=rng.uniform(0.5, 1.0, N_HANDS),
        elbow_position=rng.normal(scale=0.3, size=(N_HANDS, 3)),
        wrist_position=rng.normal(scale=0.3, size=(N_HANDS, 3)),
        relation=np.array([rng.uniform(0.2, 1.5), rng.uniform(-1.0, 1.0)]),
        bilateral_weight=1.0,
    )


def well_conditioned(objective: FrameObjective, q: np.ndarray, ft: FrameTargets) -> bool:
    """Away from the arm-straight, palm-log-at-π and crossed-wrists (|Δy| = 0) points."""
    robot = objective.robot
    feats = robot.features(robot.configuration_from_arms(q))
    for side in range(N_HANDS):
        u = feats.elbow[side] - feats.shoulder[side]
        f = feats.wrist[side] - feats.elbow[side]
        s = np.linalg.norm(np.cross(u, f)) / (np.linalg.norm(u) * np.linalg.norm(f))
        rel = ft.palm_rotation[side].T @ feats.palm_rotation[side]
        if s < MIN_SIN_FOR_FD or (np.trace(rel) - 1.0) / 2.0 < -1.0 + MIN_SIN_FOR_FD:
            return False
    return abs(feats.wrist[RIGHT, 1] - feats.wrist[0, 1]) > 1e-3


@pytest.mark.parametrize("term", [*ALL_TERMS, "regularization"])
def test_objective_jacobian_matches_central_differences(haier, rng, term):
    objective = FrameObjective(haier, ObjectiveWeights())
    free = np.ones(haier.arm_dof, dtype=bool)
    terms = () if term == "regularization" else (term,)
    regularize = term == "regularization"
    checked = 0
    while checked < FD_CONFIGURATIONS:
        q = rng.uniform(haier.arm_lower, haier.arm_upper)
        ft = random_frame_targets(rng)
        if not well_conditioned(objective, q, ft):
            continue
        anchor = rng.uniform(haier.arm_lower, haier.arm_upper)
        r, J = objective.evaluate(q, ft, terms, free, anchor, regularize=regularize)
        assert J is not None and J.shape == (r.size, haier.arm_dof) and r.size > 0
        numeric = np.empty_like(J)
        for k in range(haier.arm_dof):
            step = np.zeros(haier.arm_dof)
            step[k] = FD_STEP_RAD
            rp, _ = objective.evaluate(
                q + step, ft, terms, free, anchor, jacobians=False, regularize=regularize
            )
            rm, _ = objective.evaluate(
                q - step, ft, terms, free, anchor, jacobians=False, regularize=regularize
            )
            numeric[:, k] = (rp - rm) / (2.0 * FD_STEP_RAD)
        np.testing.assert_allclose(J, numeric, atol=FD_TOLERANCE, rtol=0.0, err_msg=term)
        checked += 1


def test_objective_jacobian_zeroes_fixed_columns(haier, rng):
    objective = FrameObjective(haier, ObjectiveWeights())
    q = rng.uniform(haier.arm_lower, haier.arm_upper)
    free = rng.uniform(size=haier.arm_dof) < 0.5
    _, J = objective.evaluate(q, random_frame_targets(rng), ALL_TERMS, free, q)
    assert J is not None and np.all(J[:, ~free] == 0.0)


@pytest.fixture(scope="module")
def round_trip(haier):
    case = round_trip_targets(haier, ROUND_TRIP_FRAMES, ROUND_TRIP_SEED)
    return case, PinocchioSolver().solve(case.targets, haier)


def test_round_trip_recovers_directions_and_palm(haier, round_trip):
    case, result = round_trip
    assert_round_trip(haier, case, result)


def test_round_trip_respects_limits(haier, round_trip):
    assert_within_limits(haier, round_trip[1])


def test_unreachable_targets_respect_limits(haier):
    result = PinocchioSolver(candidates=2).solve(unreachable_targets(haier, 20, 3), haier)
    assert_within_limits(haier, result)


def test_unilateral_targets_hold_the_inactive_arm_at_the_reference(haier):
    case = round_trip_targets(haier, 10, ROUND_TRIP_SEED + 1, active=(True, False))
    result = PinocchioSolver().solve(case.targets, haier)
    q_ref = haier.reference_commands[: haier.arm_dof]
    right = haier.arm_slice(RIGHT)
    assert np.array_equal(result.q_arms[:, right], np.broadcast_to(q_ref[right], (10, 7)))


def test_same_input_gives_identical_output(haier):
    targets = round_trip_targets(haier, 8, ROUND_TRIP_SEED + 2).targets
    first = PinocchioSolver().solve(targets, haier).q_arms
    again = PinocchioSolver().solve(targets, haier).q_arms
    assert np.array_equal(first, again)
