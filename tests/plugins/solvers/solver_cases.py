"""Shared solver test cases: round-trip targets from the robot's own forward kinematics.

Imported by the per-solver test modules (pytest puts this directory on ``sys.path``).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from retarget_framework import robot_check
from retarget_framework.geometry import (
    angle_between_deg,
    arm_geometry,
    rotation_angle_deg,
)
from retarget_framework.robot import ArmFeatures, RobotKinematics
from retarget_framework.types import N_HANDS, GeometricTargets, IKResult

ROUND_TRIP_FRAMES = 200
ROUND_TRIP_SEED = 20261214
DIRECTION_TOL_DEG = 1.0  # recovered upper-arm, forearm and palm directions [deg]


class RoundTrip(NamedTuple):
    q_true: np.ndarray  # (T, A) sampled configurations [rad]
    targets: GeometricTargets
    features: ArmFeatures  # of q_true


def round_trip_targets(
    robot: RobotKinematics, frames: int, seed: int, active: tuple[bool, bool] = (True, True)
) -> RoundTrip:
    """Targets a configuration sampled uniformly within the limits reaches exactly
    (:func:`retarget_framework.robot_check.round_trip_targets`), with the chosen arms active."""
    q, targets = robot_check.round_trip_targets(robot, frames, seed)
    bilateral = all(active)
    targets = dataclasses.replace(
        targets,
        active=np.broadcast_to(np.array(active), (frames, N_HANDS)).copy(),
        bilateral_weight=np.full(frames, 1.0 if bilateral else 0.0),
    )
    return RoundTrip(q, targets, robot.features_batch(q))


def direction_errors_deg(
    robot: RobotKinematics, case: RoundTrip, result: IKResult
) -> dict[str, np.ndarray]:
    """(T, H) angle errors of the recovered upper arm, forearm and palm [deg]."""
    got = robot.features_batch(result.q_arms)
    want = case.features
    geo_got = arm_geometry(got.shoulder, got.elbow, got.wrist)
    geo_want = arm_geometry(want.shoulder, want.elbow, want.wrist)
    return {
        "upper_arm": angle_between_deg(geo_got.upper_arm, geo_want.upper_arm),
        "forearm": angle_between_deg(geo_got.forearm, geo_want.forearm),
        "palm": rotation_angle_deg(got.palm_rotation, want.palm_rotation),
    }


def assert_round_trip(robot: RobotKinematics, case: RoundTrip, result: IKResult) -> None:
    errors = direction_errors_deg(robot, case, result)
    for name, err in errors.items():
        bad = np.flatnonzero(err.max(axis=1) > DIRECTION_TOL_DEG)
        assert bad.size == 0, (
            f"{name} off by more than {DIRECTION_TOL_DEG} deg at frames {bad.tolist()}: "
            f"{np.round(err.max(axis=1)[bad], 3).tolist()} deg"
        )


def assert_within_limits(robot: RobotKinematics, result: IKResult) -> None:
    q = result.q_arms
    assert np.all(np.isfinite(q))
    below = np.argwhere(q < robot.arm_lower)
    above = np.argwhere(q > robot.arm_upper)
    assert below.size == 0 and above.size == 0, f"limits violated at (frame, joint) {below} {above}"


def unreachable_targets(robot: RobotKinematics, frames: int, seed: int) -> GeometricTargets:
    """Random directions, palms and relations (mostly unreachable): they press the limits."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)

    def directions() -> np.ndarray:
        v = rng.normal(size=(frames, N_HANDS, 3))
        return v / np.linalg.norm(v, axis=-1, keepdims=True)

    palms = Rotation.random(frames * N_HANDS, random_state=seed).as_matrix()
    u, f = directions(), directions()
    c = np.clip(np.sum(u * f, axis=-1), -1.0, 1.0)
    bend = f - c[..., None] * u
    bend /= np.linalg.norm(bend, axis=-1, keepdims=True)
    return GeometricTargets(
        sequence="unreachable",
        fps=30.0,
        active=np.ones((frames, N_HANDS), dtype=bool),
        palm_rotation_robot=palms.reshape(frames, N_HANDS, 3, 3),
        upper_arm_dir_robot=u,
        forearm_dir_robot=f,
        elbow_flexion_rad=np.arccos(c),
        elbow_bend_dir_robot=bend,
        elbow_bend_weight=np.ones((frames, N_HANDS)),
        wrist_relation=np.stack(
            [rng.uniform(0.0, 2.0, frames), rng.uniform(-1.5, 1.5, frames)], axis=-1
        ),
        bilateral_weight=np.ones(frames),
    )
