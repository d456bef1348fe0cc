"""Retargeting metrics: the self-report (retarget.*) and the truth (truth.*, truth.camera.*).

Known answers from a 'person' built out of the robot's own forward kinematics: the
robot's trajectory reproduces it exactly, so every error against it is zero -- unless the
person turns (camera-axes truth sees the turn) or the run's calibration frame is wrong
(the truth palm sees it, the self-report cannot).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from retarget_framework.metrics import (
    retarget_errors,
    retarget_metrics,
    truth_retarget_metrics,
)
from retarget_framework.types import R_CAMERA_TO_ROBOT, GroundTruth, HumanMotion
from retarget_plugins.targets.geometry import RelativeGeometry

HIP_DROP_M = 0.5  # hips below the shoulders [m, robot base]


def _person(haier, q_arms: np.ndarray, yaw_deg: np.ndarray, scale: float = 1.2) -> HumanMotion:
    """The robot's joints and palms, scaled and turned by ``yaw_deg`` (T,) about the
    vertical through the shoulder midpoint, seen by a camera 2.5 m in front."""
    f = haier.features_batch(q_arms)
    T = q_arms.shape[0]
    mid = f.shoulder.mean(axis=1, keepdims=True)  # (T, 1, 3)
    R = Rotation.from_euler("z", yaw_deg[:, None], degrees=True).as_matrix()  # (T, 3, 3) robot axes

    def cam(p: np.ndarray) -> np.ndarray:  # (T, ..., 3) robot base -> camera
        extra = p.ndim - 2
        Rb = R.reshape(T, *([1] * extra), 3, 3)
        m = mid.reshape(T, *([1] * extra), 3)
        turned = np.einsum("...ij,...j->...i", Rb, scale * (p - m))
        return turned @ R_CAMERA_TO_ROBOT + np.array([0.0, 0.0, 2.5])

    hips = f.shoulder + np.array([0.0, 0.0, -HIP_DROP_M])
    local = np.zeros((21, 3))  # a hand whose palm frame is the robot palm frame
    local[9], local[5], local[17], local[13] = (
        [0.09, 0, 0],
        [0.085, -0.025, 0],
        [0.075, 0.03, 0],
        [0.08, 0.012, 0],
    )
    for i in range(1, 21):
        if not local[i].any():
            local[i] = local[(i - 1) // 4 * 4 + 1] * (1.0 + 0.1 * ((i - 1) % 4))
    hands = f.wrist[:, :, None] + np.einsum("thij,kj->thki", f.palm_rotation, local) / scale
    return HumanMotion(
        sequence="robot_person",
        fps=30.0,
        shoulders=cam(f.shoulder),
        elbows=cam(f.elbow),
        wrists=cam(f.wrist),
        hands=cam(hands),
        hips=cam(hips),
        valid=np.ones(T, dtype=bool),
        hand_valid=np.ones((T, 2), dtype=bool),
    )


def _q(haier, rng: np.random.Generator, T: int = 12) -> np.ndarray:
    """Reference pose for frames 0-3 (the calibration frames), then random poses."""
    q = np.tile(haier.reference_commands[: haier.arm_dof], (T, 1))
    lo, hi = haier.arm_lower, haier.arm_upper
    q[4:] = rng.uniform(lo + 0.2 * (hi - lo), hi - 0.2 * (hi - lo), size=(T - 4, haier.arm_dof))
    return q


def _metrics(haier, motion, truth_motion, q, frame="torso"):
    targets = RelativeGeometry(frame=frame, torso_smoothing_frames=0.0).extract(motion, haier)
    errors = retarget_errors(motion, q, haier, targets)
    self_report, _ = retarget_metrics(errors, targets.active, motion.valid)
    truth, reasons = truth_retarget_metrics(
        GroundTruth(motion=truth_motion), motion, q, haier, targets
    )
    return targets, self_report, truth, reasons


def test_robot_reproducing_the_person_has_zero_error_everywhere(haier, rng) -> None:
    q = _q(haier, rng)
    person = _person(haier, q, np.zeros(q.shape[0]))
    targets, report, truth, _ = _metrics(haier, person, person, q)
    assert set(targets.calibration_frames[0]) <= {0, 1, 2, 3}
    for key in ("upper_arm_deg", "forearm_deg", "elbow_bend_dir_deg", "palm_deg"):
        for stat in ("mean", "p95"):
            assert report[f"retarget.{key}_{stat}"] < 1e-3
            assert truth[f"truth.{key}_{stat}"] < 1e-3
            assert truth[f"truth.camera.{key}_{stat}"] < 1e-3
    assert report["retarget.elbow_flexion_deg_p95"] < 1e-3


def test_a_turning_person_shows_in_the_camera_truth_only(haier, rng) -> None:
    q = _q(haier, rng)
    yaw = np.r_[np.zeros(4), np.linspace(-40.0, 40.0, q.shape[0] - 4)]
    person = _person(haier, q, yaw)
    _, report, truth, _ = _metrics(haier, person, person, q, frame="torso")
    # The robot copies the arms relative to the torso: right in the torso frame...
    assert truth["truth.upper_arm_deg_mean"] < 1e-3 and report["retarget.upper_arm_deg_mean"] < 1e-3
    # ...and off by the turn in camera axes.
    assert truth["truth.camera.upper_arm_deg_mean"] > 10.0
    assert truth["truth.camera.upper_arm_deg_p95"] > 25.0
    # In camera mode the self-report is measured in camera axes: the same robot motion
    # is scored against the turned directions there.
    _, camera_report, camera_truth, _ = _metrics(haier, person, person, q, frame="camera")
    assert camera_report["retarget.upper_arm_deg_mean"] == pytest.approx(
        camera_truth["truth.camera.upper_arm_deg_mean"], abs=1e-6
    )


def test_a_wrong_calibration_shows_in_the_truth_not_in_the_self_report(haier, rng) -> None:
    q = _q(haier, rng)
    truth_motion = _person(haier, q, np.zeros(q.shape[0]))
    # The estimated hands at the calibration frames are turned by 20° (landmark noise at
    # the frames the calibration trusts); elsewhere they are exact.
    turn = Rotation.from_rotvec(np.deg2rad([0.0, 20.0, 0.0])).as_matrix()
    hands = truth_motion.hands.copy()
    wrist = hands[:4, :, :1]
    hands[:4] = wrist + (hands[:4] - wrist) @ turn.T
    estimated = dataclasses.replace(truth_motion, hands=hands)
    targets = RelativeGeometry().extract(estimated, haier)
    # The robot follows its targets exactly: a palm calibrated on the turned frames.
    C = targets.palm_calibration_robot
    assert C is not None
    achieved_palms = targets.palm_rotation_robot
    assert np.allclose(
        achieved_palms[4:], C[None] @ haier.features_batch(q).palm_rotation[4:], atol=1e-9
    )
    # Score the robot that reproduces the person exactly: the self-report blames the
    # robot for the calibration (it compares with the mis-calibrated targets)...
    errors = retarget_errors(estimated, q, haier, targets)
    self_report, _ = retarget_metrics(errors, targets.active, estimated.valid)
    truth, _ = truth_retarget_metrics(
        GroundTruth(motion=truth_motion), estimated, q, haier, targets
    )
    assert self_report["retarget.palm_deg_p95"] == pytest.approx(20.0, abs=0.5)
    # ...while the truth, calibrated at the same frames on the true hands, sees none.
    assert truth["truth.palm_deg_mean"] < 1e-3


def test_truth_metrics_without_truth_or_with_other_frames(haier, rng) -> None:
    q = _q(haier, rng, T=6)
    person = _person(haier, q, np.zeros(6))
    targets = RelativeGeometry().extract(person, haier)
    m, reasons = truth_retarget_metrics(None, person, q, haier, targets)
    assert len(m) == 16 and all(np.isnan(v) for v in m.values())
    assert set(reasons) == set(m) and "no ground truth" in next(iter(reasons.values()))
    m, reasons = truth_retarget_metrics(GroundTruth(motion=person), person, q[:5], haier, targets)
    assert all(np.isnan(v) for v in m.values()) and "6 frames" in reasons["truth.palm_deg_mean"]
