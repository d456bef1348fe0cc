"""Reach-to-grasp task metrics of the paper's section VI-E, measured against ground truth.

The paper places each object "at calibrated corresponding locations in the demonstration
and robot workspaces". The correspondence used here is the one the absolute-position
baseline also uses: a human point ``p`` maps to the robot workspace as

    p_robot = s_robot[h] + (L_robot[h] / L_human[h]) · R_CR (p − s_human[h])

with ``s`` the shoulder of the grasping side ``h`` (the human's per frame, the robot's at
its reference pose), ``L`` that arm's length (upper arm + forearm; the human's is the
median over valid frames) and ``R_CR`` the camera-to-robot axis conversion. The metrics:

- ``task.wrist_approach_deg``: angle between the robot wrist's displacement and the human
  wrist's displacement (robot axes) over the final approach, i.e. from
  :data:`APPROACH_WINDOW_S` before the grasp onset to the final frame. A direction is
  invariant to the correspondence's scale and offset, so this needs no calibration.
- ``task.wrist_disp_onset_mm`` / ``task.wrist_disp_final_mm``: distance [mm] between the
  robot wrist and the mapped human wrist at the grasp onset and at the final frame.

The grasping side is the hand whose true wrist ends closest to the object; the onset is
the ground truth's (the first frame labelled ``grasp``). Every metric is NaN, with the
reason, for signing sequences and for sources without ground truth.
"""

from __future__ import annotations

import numpy as np

from retarget_framework.geometry import angle_between_deg, camera_to_robot
from retarget_framework.robot import RobotKinematics
from retarget_framework.types import FloatArray, GroundTruth

APPROACH_WINDOW_S = 0.5  # [s] the final approach starts this long before the grasp onset
MIN_APPROACH_M = 1e-3  # [m] a wrist moving less than this over the approach has no direction
TASK_KEYS = ("task.wrist_approach_deg", "task.wrist_disp_onset_mm", "task.wrist_disp_final_mm")


def _undefined(why: str) -> tuple[dict[str, float], dict[str, str]]:
    return dict.fromkeys(TASK_KEYS, float("nan")), dict.fromkeys(TASK_KEYS, why)


def grasp_side(truth: GroundTruth) -> int:
    """The hand (0 left, 1 right) whose true wrist ends closest to the grasped object."""
    assert truth.object_position_camera is not None
    final_wrists = truth.motion.wrists[-1]  # (H, 3) camera [m]
    return int(np.argmin(np.linalg.norm(final_wrists - truth.object_position_camera, axis=-1)))


def map_to_robot_workspace(
    points_camera: FloatArray,
    shoulder_camera: FloatArray,
    human_arm_length_m: float,
    robot: RobotKinematics,
    side: int,
) -> FloatArray:
    """(T, 3) human points (camera [m]) -> the robot's corresponding workspace points [m].

    ``shoulder_camera`` is (T, 3), the human shoulder of ``side`` at each frame.
    """
    ref = robot.reference_features
    robot_length = float(
        np.linalg.norm(ref.elbow[side] - ref.shoulder[side])
        + np.linalg.norm(ref.wrist[side] - ref.elbow[side])
    )
    scale = robot_length / max(human_arm_length_m, 1e-6)
    return ref.shoulder[side] + scale * camera_to_robot(points_camera - shoulder_camera)


def task_metrics(
    truth: GroundTruth | None, q_arms: FloatArray, robot: RobotKinematics, fps: float
) -> tuple[dict[str, float], dict[str, str]]:
    """``task.*`` metrics of the robot arm motion ``q_arms`` (T, A) and why any is NaN.

    ``q_arms`` must be frame-aligned with the ground truth (the conditioned trajectory,
    before resampling), at ``fps`` [frames/s].
    """
    if truth is None:
        return _undefined("the observer gives no ground truth (task metrics need the demo)")
    if truth.kind != "grasp":
        return _undefined(f"{truth.kind} sequence: task metrics are defined for reach-to-grasp")
    if truth.grasp_onset_frame is None or truth.object_position_camera is None:
        return _undefined("the ground truth has no grasp onset or object position")
    motion = truth.motion
    T = q_arms.shape[0]
    if motion.frames != T:
        return _undefined(
            f"the trajectory has {T} frames, the ground truth {motion.frames}: not aligned"
        )
    side = grasp_side(truth)
    onset = int(truth.grasp_onset_frame)
    start = max(0, onset - round(APPROACH_WINDOW_S * fps))
    robot_wrist = robot.features_batch(q_arms).wrist[:, side]  # (T, 3) robot base [m]

    valid = motion.valid
    human_length = float(
        np.median(
            np.linalg.norm(motion.elbows[valid, side] - motion.shoulders[valid, side], axis=-1)
            + np.linalg.norm(motion.wrists[valid, side] - motion.elbows[valid, side], axis=-1)
        )
    )
    mapped = map_to_robot_workspace(
        motion.wrists[:, side], motion.shoulders[:, side], human_length, robot, side
    )  # (T, 3) robot base [m]

    m: dict[str, float] = {}
    reasons: dict[str, str] = {}
    human_approach = camera_to_robot(motion.wrists[-1, side] - motion.wrists[start, side])
    robot_approach = robot_wrist[-1] - robot_wrist[start]
    if min(np.linalg.norm(human_approach), np.linalg.norm(robot_approach)) < MIN_APPROACH_M:
        m["task.wrist_approach_deg"] = float("nan")
        reasons["task.wrist_approach_deg"] = (
            f"a wrist moved less than {MIN_APPROACH_M * 1e3:.0f} mm over the final approach "
            f"(frames {start}..{T - 1}): no approach direction"
        )
    else:
        m["task.wrist_approach_deg"] = float(angle_between_deg(robot_approach, human_approach))
    m["task.wrist_disp_onset_mm"] = float(1e3 * np.linalg.norm(robot_wrist[onset] - mapped[onset]))
    m["task.wrist_disp_final_mm"] = float(1e3 * np.linalg.norm(robot_wrist[-1] - mapped[-1]))
    return m, reasons
