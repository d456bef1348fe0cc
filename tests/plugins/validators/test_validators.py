"""MuJoCo kinematic playback: limits, finiteness, and clearance against an independent
distance computation (Pinocchio's coal collision geometry of the same URDF)."""

from __future__ import annotations

import numpy as np
import pytest

from retarget_framework.errors import ConfigError
from retarget_framework.types import RobotTrajectory
from retarget_plugins.validators.playback import MujocoPlayback

CLEARANCE_TOL_M = 1e-4  # MuJoCo's convex distance vs coal's, same primitives [m]


def _trajectory(haier, q: np.ndarray) -> RobotTrajectory:
    T = q.shape[0]
    return RobotTrajectory("test", q, haier.command_names, 30.0, np.arange(T) / 30.0, np.zeros(T))


def _hands_forward(haier, inward: float) -> np.ndarray:
    """Commands with both forearms forward and the upper arms rolled ``inward`` [rad]."""
    q = haier.reference_commands.copy()
    for side, outward_sign in ((0, 1.0), (1, -1.0)):
        s = haier.arm_slice(side)
        q[s.start + 0] = -1.2  # shoulder pitch: arm forward
        q[s.start + 1] = -outward_sign * inward  # shoulder roll toward the midline
        q[s.start + 3] = 1.2  # elbow
    return q


def _coal_clearance(haier, commands: np.ndarray) -> float:
    import pinocchio as pin

    urdf = haier.description.urdf_path
    geom = pin.buildGeomFromUrdf(
        haier.model, str(urdf), pin.GeometryType.COLLISION, package_dirs=[str(urdf.parent)]
    )
    left = {i for i, g in enumerate(geom.geometryObjects) if g.name.startswith("left_")}
    right = {i for i, g in enumerate(geom.geometryObjects) if g.name.startswith("right_")}
    for a in left:
        for b in right:
            geom.addCollisionPair(pin.CollisionPair(a, b))
    data = pin.GeometryData(geom)
    pin.computeDistances(haier.model, haier.data, geom, data, haier.configuration(commands))
    return min(r.min_distance for r in data.distanceResults)


@pytest.mark.parametrize("inward", [0.0, 0.15, 0.3])
def test_clearance_matches_an_independent_distance(haier, inward: float) -> None:
    q = _hands_forward(haier, inward)
    metrics = MujocoPlayback().validate(_trajectory(haier, q[None]), haier)
    assert metrics["validation.min_clearance_m"] == pytest.approx(
        _coal_clearance(haier, q), abs=CLEARANCE_TOL_M
    )


def test_reference_pose_is_clear_and_within_limits(haier) -> None:
    q = np.repeat(haier.reference_commands[None], 5, axis=0)
    metrics = MujocoPlayback(margin_m=0.02).validate(_trajectory(haier, q), haier)
    assert metrics == {
        "validation.finite": 1.0,
        "validation.joint_limit_violations": 0,
        "validation.clearance_ok_fraction": 1.0,
        "validation.clearance_violations": 0,
        "validation.playback_velocity_violations": 0,
        "validation.min_clearance_m": pytest.approx(_coal_clearance(haier, q[0]), abs=1e-4),
    }


def test_clearance_fraction_counts_frames_below_the_margin(haier) -> None:
    apart = haier.reference_commands
    close = _hands_forward(haier, 0.3)
    gap = _coal_clearance(haier, close)
    q = np.stack([apart, close, close, apart])
    validator = MujocoPlayback(margin_m=gap + 0.01)  # only the `apart` frames clear it
    metrics = validator.validate(_trajectory(haier, q), haier)
    assert metrics["validation.clearance_ok_fraction"] == 0.5
    assert metrics["validation.clearance_violations"] == 2
    assert metrics["validation.min_clearance_m"] == pytest.approx(gap, abs=CLEARANCE_TOL_M)


def test_playback_counts_steps_faster_than_the_velocity_limits(haier) -> None:
    q = np.repeat(haier.reference_commands[None], 4, axis=0)
    limit = float(haier.velocity_limit[0])  # [rad/s]
    q[2:, 0] += 1.5 * limit / 30.0  # one interval at 1.5x the limit on the first joint
    metrics = MujocoPlayback().validate(_trajectory(haier, q), haier)
    assert metrics["validation.playback_velocity_violations"] == 1


def test_margin_defaults_to_the_clearance_stage_margin() -> None:
    from omegaconf import OmegaConf

    from retarget_plugins.validators.playback import MujocoPlaybackConfig

    cfg = OmegaConf.create({"clearance": {"margin_m": 0.035}})
    cfg.validator = OmegaConf.structured(MujocoPlaybackConfig)
    assert cfg.validator.margin_m == 0.035
    alone = OmegaConf.create({"validator": OmegaConf.structured(MujocoPlaybackConfig)})
    assert alone.validator.margin_m == 0.02  # clearance=none: its own default


def test_limit_violations_count_frames_and_mimic_joints(haier) -> None:
    q = np.repeat(haier.reference_commands[None], 4, axis=0)
    elbow = haier.command_names.index("left_elbow_joint")
    q[1:3, elbow] = haier.upper[elbow] + 0.1  # two frames over the elbow's range
    metrics = MujocoPlayback().validate(_trajectory(haier, q), haier)
    assert metrics["validation.joint_limit_violations"] == 2
    # A hand channel past its range also drags its mimic (distal) joint past its own.
    index = haier.command_names.index("right_index_joint")
    q2 = np.repeat(haier.reference_commands[None], 1, axis=0)
    q2[0, index] = haier.upper[index] + 0.2
    metrics = MujocoPlayback().validate(_trajectory(haier, q2), haier)
    assert metrics["validation.joint_limit_violations"] == 2


def test_non_finite_frames_are_reported(haier) -> None:
    q = np.repeat(haier.reference_commands[None], 3, axis=0)
    q[1, 0] = np.nan
    metrics = MujocoPlayback().validate(_trajectory(haier, q), haier)
    assert metrics["validation.finite"] == 0.0
    assert metrics["validation.clearance_ok_fraction"] == pytest.approx(2 / 3)


def test_bad_margin_and_foreign_trajectory_are_config_errors(haier) -> None:
    with pytest.raises(ConfigError, match="margin_m"):
        MujocoPlayback(margin_m=-0.01)
    q = haier.reference_commands[None]
    wrong = RobotTrajectory(
        "x", q, tuple(reversed(haier.command_names)), 30.0, np.zeros(1), np.zeros(1)
    )
    with pytest.raises(ConfigError, match="expects"):
        MujocoPlayback().validate(wrong, haier)
