"""Target extractors on robot-generated human motion (known answers)."""

from __future__ import annotations

import numpy as np
import pytest

from retarget_framework.errors import ConfigError
from retarget_framework.geometry import angle_between_deg, rotation_angle_deg
from retarget_framework.types import R_CAMERA_TO_ROBOT, HumanMotion
from retarget_plugins.targets.geometry import AbsolutePosition, RelativeGeometry


def _robot_as_human(haier, q_arms: np.ndarray, scale: float = 1.3) -> HumanMotion:
    """A 'person' whose joints are the robot's, scaled and seen by a camera 2.5 m away."""
    f = haier.features_batch(q_arms)
    to_cam = R_CAMERA_TO_ROBOT.T
    offset = np.array([0.0, 0.0, 2.5])

    def cam(p: np.ndarray) -> np.ndarray:
        return scale * p @ to_cam.T + offset

    T = q_arms.shape[0]
    hands = np.zeros((T, 2, 21, 3))
    for t in range(T):
        for h in range(2):
            R = to_cam @ f.palm_rotation[t, h]  # palm frame in camera axes
            local = np.zeros((21, 3))
            local[9] = [0.09, 0.0, 0.0]
            local[5] = [0.085, -0.025, 0.0]
            local[17] = [0.075, 0.03, 0.0]
            local[13] = [0.08, 0.012, 0.0]
            for i in range(1, 21):
                if not local[i].any():
                    local[i] = local[(i - 1) // 4 * 4 + 1] * (1.0 + 0.1 * ((i - 1) % 4))
            hands[t, h] = cam(f.wrist[t, h]) + local @ R.T
    return HumanMotion(
        sequence="robot_as_human",
        fps=30.0,
        shoulders=cam(f.shoulder),
        elbows=cam(f.elbow),
        wrists=cam(f.wrist),
        hands=hands,
        valid=np.ones(T, dtype=bool),
        hand_valid=np.ones((T, 2), dtype=bool),
    )


def test_relative_geometry_recovers_robot_directions(haier, rng: np.random.Generator) -> None:
    q = np.tile(haier.reference_commands[: haier.arm_dof], (8, 1))
    q[1:] = rng.uniform(haier.arm_lower, haier.arm_upper, size=(7, haier.arm_dof))
    motion = _robot_as_human(haier, q)
    targets = RelativeGeometry().extract(motion, haier)
    f = haier.features_batch(q)
    u = (f.elbow - f.shoulder) / np.linalg.norm(f.elbow - f.shoulder, axis=-1, keepdims=True)
    assert targets.upper_arm_dir_robot is not None
    assert np.max(angle_between_deg(targets.upper_arm_dir_robot, u)) < 1e-6
    # Frame 0 is the reference pose, so calibration is exact and every palm target equals
    # the robot's own palm (the test hand's frame is the robot palm frame).
    assert (
        np.max(rotation_angle_deg(targets.palm_rotation_robot, f.palm_rotation)) < 1e-4
    )  # arccos resolution near 0
    assert targets.active.all() and targets.bilateral
    assert targets.wrist_relation is not None and targets.bilateral_weight is not None
    # Relations are weighted where both forearms are raised (not at the reference pose).
    raised = angle_between_deg(f.wrist - f.elbow, np.array([0.0, 0.0, -1.0])) > 30.0
    np.testing.assert_array_equal(targets.bilateral_weight, raised.all(axis=1))
    assert targets.bilateral_weight[0] == 0.0


def test_inactive_arm_and_unilateral(haier) -> None:
    q = np.tile(haier.reference_commands[: haier.arm_dof], (5, 1))
    q[2:, 7] = -1.2  # right shoulder pitch: raise the right arm forward
    q[2:, 10] = 1.0
    targets = RelativeGeometry().extract(_robot_as_human(haier, q), haier)
    assert not targets.active[:, 0].any() and targets.active[:, 1].all()
    assert not targets.bilateral
    assert targets.bilateral_weight is not None and not targets.bilateral_weight.any()


def test_absolute_position_scales_to_the_robot(haier, rng: np.random.Generator) -> None:
    q = np.tile(haier.reference_commands[: haier.arm_dof], (6, 1))
    q[1:] = rng.uniform(haier.arm_lower, haier.arm_upper, size=(5, haier.arm_dof))
    targets = AbsolutePosition().extract(_robot_as_human(haier, q, scale=1.4), haier)
    f = haier.features_batch(q)
    assert targets.wrist_position_robot is not None and targets.upper_arm_dir_robot is None
    np.testing.assert_allclose(targets.wrist_position_robot, f.wrist, atol=1e-9)


def test_calibration_frame_outside_sequence(haier) -> None:
    q = np.tile(haier.reference_commands[: haier.arm_dof], (3, 1))
    with pytest.raises(ConfigError, match=r"calibration_frame=7.*0\.\.2"):
        RelativeGeometry(calibration_frame=7).extract(_robot_as_human(haier, q), haier)
    with pytest.raises(ConfigError, match="height_bound"):
        RelativeGeometry(height_bound=0.0)
