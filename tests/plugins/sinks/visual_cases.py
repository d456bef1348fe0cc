"""A real demo sequence as a SequenceResult, for the plots, rerun and video sinks' tests.

The demo observer, the framewise reconstructor and the relative-geometry targets run as
in a retargeting run; the IK is replaced by a known arm motion (the reference pose plus
per-joint sinusoids of known amplitude) so the fixture is fast and the robot visibly
moves in every frame. Errors are the engine's per-frame series for that motion.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from retarget_framework.metrics import retarget_errors
from retarget_framework.robot import RobotKinematics
from retarget_framework.stages.sink import RunContext, SequenceResult
from retarget_framework.types import HandCommands, IKResult, RobotTrajectory
from retarget_plugins.observers.demo import DemoObserver
from retarget_plugins.reconstruction.framewise import Framewise
from retarget_plugins.targets.geometry import RelativeGeometry

SEQUENCE = "person"  # bilateral sign: both arms active
FPS = 10.0  # [frames/s] a short clip: the sequence's fixed duration at 10 frames/s
ARM_SWING_RAD = 0.4  # amplitude of the known arm motion [rad]
SWING_PERIOD_S = 2.0


def arm_motion(robot: RobotKinematics, frames: int, fps: float) -> np.ndarray:
    """(T, A) reference arm pose plus sinusoids, clipped to the limits [rad]."""
    t_s = np.arange(frames) / fps
    phase = 2 * np.pi * t_s[:, None] / SWING_PERIOD_S + np.arange(robot.arm_dof)[None, :]
    q = robot.reference_commands[: robot.arm_dof] + ARM_SWING_RAD * np.sin(phase)
    return np.clip(q, robot.arm_lower, robot.arm_upper)


def demo_result(robot: RobotKinematics, states_raw: bool = False) -> SequenceResult:
    observations = DemoObserver(sequence=SEQUENCE, fps=FPS).observe(SEQUENCE)
    motion = Framewise().reconstruct(observations)
    targets = RelativeGeometry().extract(motion, robot)
    T = observations.frames
    q_arms = arm_motion(robot, T, FPS)
    ik = IKResult(q_arms=q_arms, residual=np.zeros(T), converged=np.ones(T, dtype=bool))
    hands_desc = robot.description.hands
    channels = np.stack(
        [np.tile(np.asarray(h.preset(h.reference_state)), (T, 1)) for h in hands_desc], axis=1
    )
    decoded = tuple(("open",) * (T // 2) + ("fist",) * (T - T // 2) for _ in range(2))
    raw = tuple(tuple("one" if t % 5 == 0 else s for t, s in enumerate(d)) for d in decoded)
    hands = HandCommands(
        channels=channels,
        states=(decoded[0], decoded[1]),
        states_raw=(raw[0], raw[1]) if states_raw else None,
    )
    q = np.tile(robot.reference_commands, (T, 1))
    q[:, : robot.arm_dof] = q_arms
    trajectory = RobotTrajectory(
        sequence=SEQUENCE,
        q=q,
        names=robot.command_names,
        fps=FPS,
        t=np.arange(T) / FPS,
        residual=np.zeros(T),
        hand_states=hands.states,
    )
    errors = retarget_errors(motion, q_arms, robot, targets)
    series = {
        "retarget.upper_arm_deg": errors.upper_arm_deg,
        "retarget.forearm_deg": errors.forearm_deg,
        "retarget.elbow_bend_dir_deg": errors.bend_deg,
        "retarget.elbow_flexion_deg": errors.flexion_deg,
        "retarget.palm_deg": errors.palm_deg,
    }
    return SequenceResult(
        observations=observations,
        motion=motion,
        targets=targets,
        ik=ik,
        hands=hands,
        trajectory_before_filter=trajectory,
        trajectory=trajectory,
        robot=robot,
        metrics={"sequence": SEQUENCE, "frames": T},
        series=series,
    )


def context(directory: Path) -> RunContext:
    return RunContext(sequence_dir=directory / SEQUENCE, stages={}, settings={})
