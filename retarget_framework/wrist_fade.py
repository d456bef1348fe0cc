"""Wrists that turn toward a hand before it is seen and relax after it is lost.

Where a hand is seen (its palm weight > 0) the IK turns the wrist to the palm target;
where it is not, nothing determines the wrist joints but the pull toward the reference
(λ_reg = 1e-5 against λ_R = 0.3), so the first frame a hand is seen switches the wrist from
its free pose to the palm target in one frame. On the G1 (asl_house.mp4, both hands first
seen at frame 5) that is a 46–72° step of the three wrist joints: the weight of the palm
term cannot be ramped instead, since any weight above ~1e-3 already wins against the
regularisation. A filter only smears such a step over its few frames.

This pass works in joint space on the joints the palm term alone decides: an arm's
*wrist joints*, the joints that turn the palm without moving the elbow or the wrist point
(:func:`wrist_joints`, from the robot's kinematics: a plugin declares nothing). In the
``fade_frames`` unseen frames next to a seen one they move from their free value toward
the seen frame's value along a raised cosine of the distance,

    q_w(t) ← (1 − c) q_w(t) + c q_w(s),   c = ½ (1 + cos(π k / (fade_frames + 1))),

k = |t − s| frames to the nearest seen frame s (in a gap with seen frames on both sides,
both pull, their weights together at most 1). The elbow and wrist positions, so every arm
target, are unchanged, and a convex combination of values within the joint limits stays
within them. Seen frames are not touched, so no fidelity metric changes.
"""

from __future__ import annotations

import numpy as np

from retarget_framework.errors import ConfigError
from retarget_framework.robot import RobotKinematics
from retarget_framework.types import BoolArray, FloatArray

FADE_FRAMES = 12  # default: about 0.4-0.5 s at 25-30 fps
STILL_M_PER_RAD = 1e-6  # a joint moving a point by less than this per radian leaves it


def check_fade_frames(fade_frames: object) -> int:
    if (
        isinstance(fade_frames, bool)
        or not isinstance(fade_frames, int | float)
        or int(fade_frames) != fade_frames
        or fade_frames < 0
    ):
        raise ConfigError(
            f"solver.wrist_fade_frames must be an integer >= 0 (0 = off), got {fade_frames!r}"
        )
    return int(fade_frames)


def wrist_joints(robot: RobotKinematics) -> list[np.ndarray]:
    """Per side, the indices into ``q_arms`` of the joints that turn the palm frame and
    move neither the elbow nor the wrist point (finite differences at the reference)."""
    q0 = np.asarray(robot.reference_commands[: robot.arm_dof], dtype=np.float64)
    eps = 1e-6
    probes = q0 + eps * np.eye(robot.arm_dof)
    f0 = robot.features_batch(q0[None])
    f = robot.features_batch(probes)  # (A, H, ...)
    moves_point = (
        np.maximum(np.abs(f.elbow - f0.elbow).max(axis=-1), np.abs(f.wrist - f0.wrist).max(axis=-1))
        / eps
    )  # (A, H) [m/rad]
    turns_palm = np.abs(f.palm_rotation - f0.palm_rotation).max(axis=(-2, -1)) / eps  # (A, H)
    out = []
    for side in range(f0.wrist.shape[1]):
        arm = np.zeros(robot.arm_dof, dtype=bool)
        arm[robot.arm_slice(side)] = True
        out.append(
            np.flatnonzero(
                arm & (moves_point[:, side] < STILL_M_PER_RAD) & (turns_palm[:, side] > 1e-3)
            )
        )
    return out


def _ramp(k: FloatArray, fade_frames: int) -> FloatArray:
    """Raised-cosine weight of a frame ``k`` frames from the nearest seen one (0 beyond)."""
    return np.where(k <= fade_frames, 0.5 * (1.0 + np.cos(np.pi * k / (fade_frames + 1))), 0.0)


def fade_wrists(
    q_arms: FloatArray,
    seen: BoolArray,
    joints: list[np.ndarray],
    fade_frames: int,
) -> FloatArray:
    """``q_arms`` (T, A) [rad] with each side's wrist joints ``joints[side]`` faded toward
    the nearest frame where ``seen[:, side]`` (T, H) in the ``fade_frames`` frames around
    the seen runs (see the module docstring). Seen frames are returned unchanged."""
    q = np.array(q_arms, dtype=np.float64, copy=True)
    T = q.shape[0]
    if fade_frames <= 0 or T == 0:
        return q
    index = np.arange(T)
    for side, cols in enumerate(joints):
        mask = np.asarray(seen[:, side], dtype=bool)
        if cols.size == 0 or not mask.any() or mask.all():
            continue
        before = np.maximum.accumulate(np.where(mask, index, -1))  # last seen frame <= t
        after = np.minimum.accumulate(np.where(mask, index, T)[::-1])[::-1]  # first >= t
        has_before, has_after = before >= 0, after < T
        c_before = np.where(has_before, _ramp(index - before, fade_frames), 0.0)
        c_after = np.where(has_after, _ramp(after - index, fade_frames), 0.0)
        total = c_before + c_after
        scale = np.where(total > 1.0, 1.0 / np.maximum(total, 1e-12), 1.0)
        c_before, c_after = c_before * scale, c_after * scale
        unseen = ~mask
        free = q[:, cols]
        anchor_before = q[np.where(has_before, before, 0)][:, cols]
        anchor_after = q[np.where(has_after, after, 0)][:, cols]
        faded = (
            (1.0 - c_before - c_after)[:, None] * free
            + c_before[:, None] * anchor_before
            + c_after[:, None] * anchor_after
        )
        q[np.ix_(unseen, cols)] = faded[unseen]
    return q
