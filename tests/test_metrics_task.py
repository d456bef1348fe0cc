"""Reach-to-grasp task metrics on human motion generated from the robot (known answers)."""

from __future__ import annotations

import numpy as np
import pytest

from retarget_framework.metrics_task import APPROACH_WINDOW_S, TASK_KEYS, task_metrics
from retarget_framework.types import R_CAMERA_TO_ROBOT, GroundTruth, HumanMotion

FPS = 30.0


def _reach(haier, T: int = 60) -> np.ndarray:
    """(T, A) arm commands: the right arm moves from the reference to a forward reach."""
    q0 = haier.reference_commands[: haier.arm_dof]
    goal = q0.copy()
    right = haier.arm_slice(1)
    goal[right] = q0[right] + np.array([-0.9, -0.2, 0.1, 1.0, 0.0, 0.2, 0.0])
    s = np.linspace(0.0, 1.0, T)[:, None]
    return q0 + s * (goal - q0)


def _robot_as_truth(
    haier, q_arms: np.ndarray, scale: float = 1.0, offset=(0.0, 0.0, 2.5), onset: int = 40
) -> GroundTruth:
    """Ground truth of a 'person' whose arms are the robot's, scaled about the origin."""
    f = haier.features_batch(q_arms)
    to_cam = R_CAMERA_TO_ROBOT.T

    def cam(p: np.ndarray) -> np.ndarray:
        return scale * p @ to_cam.T + np.asarray(offset)

    T = q_arms.shape[0]
    wrists = cam(f.wrist)
    motion = HumanMotion(
        sequence="reach",
        fps=FPS,
        shoulders=cam(f.shoulder),
        elbows=cam(f.elbow),
        wrists=wrists,
        hands=np.repeat(wrists[:, :, None, :], 21, axis=2),
        valid=np.ones(T, dtype=bool),
        hand_valid=np.ones((T, 2), dtype=bool),
    )
    grasp_point = wrists[-1, 1] + np.array([0.0, 0.0, 0.08])  # in front of the right wrist
    return GroundTruth(
        motion=motion, grasp_onset_frame=onset, object_position_camera=grasp_point, kind="grasp"
    )


@pytest.mark.parametrize("scale", [1.0, 1.4, 0.7])
def test_robot_retracing_the_mapped_human_has_zero_error(haier, scale: float) -> None:
    # The human is the robot scaled by `scale` and shifted; the workspace map undoes both,
    # so the robot motion that produced it is a perfect retargeting.
    q = _reach(haier)
    truth = _robot_as_truth(haier, q, scale=scale, offset=(0.3, -0.1, 2.0))
    m, reasons = task_metrics(truth, q, haier, FPS)
    assert reasons == {}
    assert m["task.wrist_approach_deg"] == pytest.approx(0.0, abs=1e-5)
    assert m["task.wrist_disp_onset_mm"] == pytest.approx(0.0, abs=1e-6)
    assert m["task.wrist_disp_final_mm"] == pytest.approx(0.0, abs=1e-6)


def test_displacement_and_direction_of_a_lagging_robot(haier) -> None:
    # The robot stops at frame 30 of 60: its final wrist is where the human's was at 30.
    q = _reach(haier)
    truth = _robot_as_truth(haier, q)
    lagging = q.copy()
    lagging[30:] = q[30]
    m, _ = task_metrics(truth, lagging, haier, FPS)
    wrist = haier.features_batch(q).wrist[:, 1]
    assert m["task.wrist_disp_final_mm"] == pytest.approx(
        1e3 * np.linalg.norm(wrist[-1] - wrist[30]), rel=1e-9
    )
    assert m["task.wrist_disp_onset_mm"] == pytest.approx(
        1e3 * np.linalg.norm(wrist[40] - wrist[30]), rel=1e-9
    )
    start = 40 - round(APPROACH_WINDOW_S * FPS)
    a, b = wrist[30] - wrist[start], wrist[-1] - wrist[start]
    expected = np.degrees(np.arccos(a @ b / np.linalg.norm(a) / np.linalg.norm(b)))
    assert m["task.wrist_approach_deg"] == pytest.approx(expected, abs=1e-6)


def test_signing_and_missing_truth_are_nan_with_reasons(haier) -> None:
    q = _reach(haier)
    sign = GroundTruth(motion=_robot_as_truth(haier, q).motion, kind="sign")
    for truth, word in ((sign, "sign sequence"), (None, "no ground truth")):
        m, reasons = task_metrics(truth, q, haier, FPS)
        assert set(m) == set(TASK_KEYS) and all(np.isnan(v) for v in m.values())
        assert all(word in reasons[k] for k in TASK_KEYS)


def test_a_still_robot_has_no_approach_direction(haier) -> None:
    q = _reach(haier)
    truth = _robot_as_truth(haier, q)
    still = np.repeat(q[:1], q.shape[0], axis=0)
    m, reasons = task_metrics(truth, still, haier, FPS)
    assert (
        np.isnan(m["task.wrist_approach_deg"])
        and "no approach direction" in reasons["task.wrist_approach_deg"]
    )
    assert np.isfinite(m["task.wrist_disp_final_mm"]) and m["task.wrist_disp_final_mm"] > 50.0
