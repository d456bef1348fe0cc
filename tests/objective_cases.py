"""Objective test cases shared by ``test_objective`` and the solvers' tests: random frame
targets, Pinocchio's frame placements and Jacobians, and the filter that keeps a sample
away from the objective's singular points."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from retarget_framework.objective_terms import FrameTargets
from retarget_framework.robot import RobotKinematics
from retarget_framework.types import LEFT, N_HANDS, RIGHT

MIN_SIN = 0.05  # keep flexion/bend and the palm log away from their singular points
MIN_WRIST_GAP_M = 1e-3  # and the wrists from crossing (|Δy| = 0) [m]


def random_targets(rng: np.random.Generator, active=(True, True)) -> FrameTargets:
    def unit(n: int) -> np.ndarray:
        v = rng.normal(size=(n, 3))
        return v / np.linalg.norm(v, axis=-1, keepdims=True)

    return FrameTargets(
        active=np.array(active),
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


class PinocchioFrames:
    """Placements and world-aligned Jacobians (6, A) of the robot's named frames."""

    def __init__(self, robot: RobotKinematics, q_arms: np.ndarray) -> None:
        self.robot, self.data = robot, robot.model.createData()
        pin.computeJointJacobians(robot.model, self.data, robot.configuration_from_arms(q_arms))
        pin.updateFramePlacements(robot.model, self.data)

    def __call__(self, role: str, side: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        robot, fid = self.robot, self.robot.frame_ids[role][side]
        J = pin.getFrameJacobian(
            robot.model, self.data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        placement = self.data.oMf[fid]
        return (
            np.array(placement.translation),
            np.array(placement.rotation),
            np.array(J)[:, robot.arm_v_index],
        )


def well_conditioned(robot: RobotKinematics, q: np.ndarray, ft: FrameTargets) -> bool:
    """Away from the arm-straight, palm-log-at-π and crossed-wrists points."""
    frames = PinocchioFrames(robot, q)
    for side in range(N_HANDS):
        pS, pE, pW = (frames(role, side)[0] for role in ("shoulder", "elbow", "wrist"))
        u, f = pE - pS, pW - pE
        s = np.linalg.norm(np.cross(u, f)) / (np.linalg.norm(u) * np.linalg.norm(f))
        rel = ft.palm_rotation[side].T @ frames("palm", side)[1]
        if s < MIN_SIN or (np.trace(rel) - 1.0) / 2.0 < -1.0 + MIN_SIN:
            return False
    gap = frames("wrist", RIGHT)[0][1] - frames("wrist", LEFT)[0][1]
    return abs(gap) > MIN_WRIST_GAP_M
