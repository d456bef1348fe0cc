"""Solver round trip on every installed robot: targets read off random configurations
within the limits are recovered by every installed solver.

Parametrised over :func:`retarget_framework.plugins.options`, so installing a robot
plugin (e.g. ``pip install -e plugins/robots/g1``) adds its cases with no edit here.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from retarget_framework.plugins import complete_options, options
from retarget_framework.robot import LIMIT_TOLERANCE_RAD, RobotKinematics
from retarget_framework.robot_check import (
    ROUND_TRIP_CANDIDATES,
    load_robot,
    round_trip_errors_deg,
    instantiate_entry,
    round_trip_targets,
)

FRAMES = 12  # per robot and solver: the G1 with Placo costs ~1 s per frame here
SEED = 20261215
TOLERANCE_DEG = 1.0  # recovered upper arm, forearm and palm on every frame [deg]


@functools.cache
def kinematics(robot: str) -> RobotKinematics:
    return load_robot(robot).kinematics


@pytest.mark.parametrize("solver", options("solver"))
@pytest.mark.parametrize("robot", complete_options("robot"))
def test_round_trip_recovers_directions_and_palms(robot: str, solver: str) -> None:
    kin = kinematics(robot)
    q_true, targets = round_trip_targets(kin, FRAMES, SEED)
    ik = instantiate_entry("solver", solver, {"candidates": ROUND_TRIP_CANDIDATES})
    result = ik.solve(targets, kin)
    q = result.q_arms
    assert np.all(np.isfinite(q))
    assert np.all(q >= kin.arm_lower - LIMIT_TOLERANCE_RAD)
    assert np.all(q <= kin.arm_upper + LIMIT_TOLERANCE_RAD)
    for name, err in round_trip_errors_deg(kin, q_true, q).items():
        worst = err.max(axis=1)
        bad = np.flatnonzero(worst > TOLERANCE_DEG)
        assert bad.size == 0, (
            f"{robot}/{solver}: {name} off by more than {TOLERANCE_DEG}° at frames "
            f"{bad.tolist()}: {np.round(worst[bad], 3).tolist()}°"
        )


@pytest.mark.parametrize("robot", complete_options("robot"))
def test_round_trip_targets_are_exact_at_the_samples(robot: str) -> None:
    """The objective vanishes at the sampled configurations (so the test above measures
    the solver, not inconsistent targets) — including the bilateral relation."""
    from retarget_framework.objective import FrameObjective
    from retarget_framework.objective_terms import ALL_TERMS, ObjectiveWeights, frame_targets

    kin = kinematics(robot)
    q_true, targets = round_trip_targets(kin, 8, SEED)
    objective = FrameObjective(kin, ObjectiveWeights())
    for t in range(8):
        assert objective.cost(q_true[t], frame_targets(targets, t), ALL_TERMS) < 1e-20
