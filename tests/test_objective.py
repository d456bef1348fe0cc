"""The objective of eq. (14) on every installed robot: the compiled one (``FrameObjective``,
the one-row case of ``BatchObjective``) against an oracle written here on Pinocchio's frame
placements, frame Jacobians, ``log3`` and ``Jlog3``, and its Jacobian against central
differences."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from objective_cases import PinocchioFrames, random_targets, well_conditioned

from retarget_framework.objective import FrameObjective
from retarget_framework.objective_terms import (
    ALL_TERMS,
    MIN_SIN_FLEXION,
    FrameTargets,
    ObjectiveWeights,
)
from retarget_framework.robot import RobotKinematics
from retarget_framework.types import LEFT, N_HANDS, RIGHT

ORACLE_TOLERANCE = 1e-9  # compiled vs Pinocchio oracle, residuals and Jacobian entries
ORACLE_CONFIGURATIONS = 25
FD_STEP_RAD = 1e-6  # central-difference step [rad]
FD_TOLERANCE = 1e-5  # |analytic - numeric| per Jacobian entry
FD_CONFIGURATIONS = 10


def unit_with_jacobian(v: np.ndarray, Jv: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    norm = float(np.linalg.norm(v))
    n = v / norm
    return n, (np.eye(3) - np.outer(n, n)) @ Jv / norm, norm


def oracle(
    robot: RobotKinematics,
    weights: ObjectiveWeights,
    q: np.ndarray,
    ft: FrameTargets,
    terms: tuple[str, ...],
    free: np.ndarray,
    anchor: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (14) as the module docstring of ``objective`` writes it, block by block in the
    order the objective stacks them (per arm: upper arm, forearm, flexion, bend, wrist and
    elbow position, palm; then the bilateral rows and the regularization)."""
    w = weights
    frames = PinocchioFrames(robot, q)
    rows: list[np.ndarray] = []
    jac: list[np.ndarray] = []

    def add(r: np.ndarray, J: np.ndarray, weight: float) -> None:
        if weight > 0.0:
            rows.append(math.sqrt(weight) * r)
            jac.append(math.sqrt(weight) * J)

    wrists = {}
    for side in range(N_HANDS):
        if not ft.active[side]:
            continue
        pS, _, JS = frames("shoulder", side)
        pE, _, JE = frames("elbow", side)
        pW, _, JW = frames("wrist", side)
        wrists[side] = (pW, JW[:3])
        u, Ju, _ = unit_with_jacobian(pE - pS, JE[:3] - JS[:3])
        f, Jf, _ = unit_with_jacobian(pW - pE, JW[:3] - JE[:3])
        if "upper_arm" in terms:
            add(u - ft.upper_arm[side], Ju, w.upper_arm)
        if "forearm" in terms:
            add(f - ft.forearm[side], Jf, w.forearm)
        c = float(np.clip(u @ f, -1.0, 1.0))
        dc = f @ Ju + u @ Jf  # d(u·f)/dq
        sin_t = math.sqrt(1.0 - c * c)
        if "flexion" in terms and sin_t > MIN_SIN_FLEXION:
            add(np.array([math.acos(c) - ft.flexion[side]]), -dc[None] / sin_t, w.flexion)
        if "bend" in terms:
            g = f - c * u  # the forearm's part normal to the upper arm
            b, Jb, norm = unit_with_jacobian(g, Jf - np.outer(u, dc) - c * Ju)
            if norm > MIN_SIN_FLEXION:
                add(b - ft.bend_dir[side], Jb, w.bend * ft.bend_weight[side])
        if "position" in terms:
            add(pW - ft.wrist_position[side], JW[:3], w.position)
            add(pE - ft.elbow_position[side], JE[:3], w.position)
        if "palm" in terms:
            _, R, JP = frames("palm", side)
            rel = ft.palm_rotation[side].T @ R
            add(pin.log3(rel), pin.Jlog3(rel) @ R.T @ JP[3:], w.palm * ft.palm_weight[side])
    if "bilateral" in terms and len(wrists) == N_HANDS:
        (pL, JL), (pR, JR) = wrists[LEFT], wrists[RIGHT]
        d, dy = robot.shoulder_width, pR[1] - pL[1]
        sign = 1.0 if dy >= 0.0 else -1.0
        weight = ft.bilateral_weight
        add(np.array([abs(dy) / d - ft.relation[0]]), sign * (JR[1] - JL[1])[None] / d,
            w.bilateral_x * weight)  # fmt: skip
        add(np.array([(pR[2] - pL[2]) / d - ft.relation[1]]), (JR[2] - JL[2])[None] / d,
            w.bilateral_y * weight)  # fmt: skip
    add((q - anchor) * free, np.eye(q.size) * free, w.regularization)
    J = np.vstack(jac)
    J[:, ~free] = 0.0
    return np.concatenate(rows), J


def samples(robot: RobotKinematics, rng: np.random.Generator, count: int):
    """(q, targets, free, anchor) at well-conditioned configurations; every third sample
    with only one arm active."""
    found = 0
    while found < count:
        q = rng.uniform(robot.arm_lower, robot.arm_upper)
        active = (True, True) if found % 3 else (found % 2 == 0, found % 2 == 1)
        ft = random_targets(rng, active)
        if not well_conditioned(robot, q, ft):
            continue
        free = rng.uniform(size=robot.arm_dof) < 0.7
        yield q, ft, free, rng.uniform(robot.arm_lower, robot.arm_upper)
        found += 1


@pytest.mark.parametrize("terms", [*((t,) for t in ALL_TERMS), ALL_TERMS])
def test_objective_matches_the_pinocchio_oracle(installed_robot, rng, terms):
    """Residuals and Jacobian, row by row: the kinematics, the arm terms, the palm's log map
    and the bilateral relation of the compiled objective are Pinocchio's."""
    robot, weights = installed_robot, ObjectiveWeights()
    objective = FrameObjective(robot, weights)
    for q, ft, free, anchor in samples(robot, rng, ORACLE_CONFIGURATIONS):
        r, J = objective.evaluate(q, ft, terms, free, anchor)
        want_r, want_J = oracle(robot, weights, q, ft, terms, free, anchor)
        assert J is not None and r.shape == want_r.shape and J.shape == want_J.shape
        np.testing.assert_allclose(r, want_r, atol=ORACLE_TOLERANCE, rtol=0.0)
        np.testing.assert_allclose(J, want_J, atol=ORACLE_TOLERANCE, rtol=0.0)
        np.testing.assert_allclose(
            objective.stage_cost(q, ft, terms, free, anchor), want_r @ want_r, rtol=1e-10
        )


def test_frame_rotations_match_pinocchio(installed_robot, rng):
    objective = FrameObjective(installed_robot, ObjectiveWeights())
    for _ in range(10):
        q = rng.uniform(installed_robot.arm_lower, installed_robot.arm_upper)
        frames = PinocchioFrames(installed_robot, q)
        for role in ("wrist", "palm"):
            want = np.array([frames(role, side)[1] for side in range(N_HANDS)])
            np.testing.assert_allclose(objective.rotations(q, role), want, atol=ORACLE_TOLERANCE)


@pytest.mark.parametrize("term", [*ALL_TERMS, "regularization"])
def test_objective_jacobian_matches_central_differences(installed_robot, rng, term):
    robot = installed_robot
    objective = FrameObjective(robot, ObjectiveWeights())
    free = np.ones(robot.arm_dof, dtype=bool)
    terms = () if term == "regularization" else (term,)
    regularize = term == "regularization"
    for q, ft, _, anchor in samples(robot, rng, FD_CONFIGURATIONS):
        ft = ft._replace(active=np.ones(N_HANDS, dtype=bool))
        r, J = objective.evaluate(q, ft, terms, free, anchor, regularize=regularize)
        assert J is not None and J.shape == (r.size, robot.arm_dof) and r.size > 0
        numeric = np.empty_like(J)
        for k in range(robot.arm_dof):
            step = np.zeros(robot.arm_dof)
            step[k] = FD_STEP_RAD
            rp, _ = objective.evaluate(
                q + step, ft, terms, free, anchor, jacobians=False, regularize=regularize
            )
            rm, _ = objective.evaluate(
                q - step, ft, terms, free, anchor, jacobians=False, regularize=regularize
            )
            numeric[:, k] = (rp - rm) / (2.0 * FD_STEP_RAD)
        np.testing.assert_allclose(J, numeric, atol=FD_TOLERANCE, rtol=0.0, err_msg=term)


def test_objective_jacobian_zeroes_fixed_columns(installed_robot, rng):
    robot = installed_robot
    objective = FrameObjective(robot, ObjectiveWeights())
    q = rng.uniform(robot.arm_lower, robot.arm_upper)
    free = rng.uniform(size=robot.arm_dof) < 0.5
    _, J = objective.evaluate(q, random_targets(rng), ALL_TERMS, free, q)
    assert J is not None and np.all(J[:, ~free] == 0.0)


def test_nan_palm_weight_of_an_active_arm_gives_a_nan_residual(haier, rng):
    """As a NaN target does: the frame is flagged rather than solved without its palm."""
    objective = FrameObjective(haier, ObjectiveWeights())
    q = haier.reference_commands[: haier.arm_dof]
    free = np.ones(haier.arm_dof, dtype=bool)
    ft = random_targets(rng)._replace(palm_weight=np.array([np.nan, 1.0]))
    r, J = objective.evaluate(q, ft, ALL_TERMS, free, q)
    assert np.isnan(r @ r) and J is not None and np.isnan(J).any()
    assert np.isnan(objective.stage_cost(q, ft, ALL_TERMS, free, q))
    r, _ = objective.evaluate(q, ft._replace(active=np.array([False, True])), ALL_TERMS, free, q)
    assert np.isfinite(r @ r)
    r, _ = objective.evaluate(q, ft, ("upper_arm",), free, q)
    assert np.isfinite(r @ r)
