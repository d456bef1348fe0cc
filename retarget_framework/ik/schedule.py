"""The four-stage, multi-candidate, frame-independent IK schedule shared by all solvers.

Paper, section V-D: (1) each active arm to its direction and elbow targets, (2) bilateral
refinement with the wrist relations, (3) palm orientation from the stage-2 arm, (4) joint
refinement of the full objective. Every frame starts from the robot's reference
configuration; several initialization candidates are tried and the valid one with the
lowest residual is kept. Inactive arms stay at the reference.

This module holds the stages and the rules every solver follows through them, frame by
frame (:mod:`retarget_framework.ik.frame_solver`, where a concrete solver implements only
``run_stage``) or vectorised (the ``batched`` solver): which stages a frame runs, their
tolerances, the limit test, the ties, and the arm branches carried past stage 1.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from retarget_framework.ik.config import SolverConfig
from retarget_framework.objective import FrameObjective
from retarget_framework.objective_terms import ALL_TERMS, ARM_TERMS, FrameTargets
from retarget_framework.robot import RobotKinematics
from retarget_framework.types import N_HANDS, FloatArray

STAGE_NAMES = ("arm", "bilateral", "palm", "full")
LIMIT_SLACK_RAD = 1e-9  # a candidate further outside the limits than this is invalid [rad]
TIE_BREAK_PER_RAD2 = 1e-6  # preference for configurations near the reference [cost / rad²]
COST_TIE = 1e-9  # candidates within this of the best cost are ties [cost]
BRANCH_DISTINCT_RAD = 0.05  # stage-1 arms closer than this (max joint gap) are one branch


class Stage(NamedTuple):
    name: str
    terms: tuple[str, ...]
    free: np.ndarray  # (A,) bool: joints this stage may move


def within_limits(q: FloatArray, robot: RobotKinematics) -> np.ndarray:
    """(...) configurations (..., A) that are finite and inside the arm limits (within
    :data:`LIMIT_SLACK_RAD`): the validity test of every candidate, in every solver."""
    q = np.asarray(q, dtype=np.float64)
    return (
        np.all(np.isfinite(q), axis=-1)
        & np.all(q >= robot.arm_lower - LIMIT_SLACK_RAD, axis=-1)
        & np.all(q <= robot.arm_upper + LIMIT_SLACK_RAD, axis=-1)
    )


def stage_tolerance(config: SolverConfig, name: str) -> float:
    """Cost decrease below which stage ``name`` stops (stage 1 screens: looser)."""
    return config.screen_tolerance if name == STAGE_NAMES[0] else config.tolerance


def plan_stages(objective: FrameObjective, ft: FrameTargets, bilateral: bool) -> list[Stage]:
    """The stages that apply to one frame (stage 2 only on bilateral frames)."""
    active = np.zeros(objective.robot.arm_dof, dtype=bool)
    for side in range(N_HANDS):
        if ft.active[side]:
            active |= objective.side_mask[side]
    proximal = active & objective.proximal
    distal = active & ~objective.proximal
    stages = [Stage("arm", ARM_TERMS, proximal)]
    if bilateral and ft.bilateral_weight > 0.0 and bool(np.all(ft.active)):
        stages.append(Stage("bilateral", (*ARM_TERMS, "bilateral"), proximal))
    stages.append(Stage("palm", ("palm",), distal))
    stages.append(Stage("full", ALL_TERMS, active))
    return stages


def branch_starts(
    q: FloatArray,
    side_cost: FloatArray,
    valid: np.ndarray,
    side_mask: np.ndarray,
    q_ref: FloatArray,
    branches: int,
    tolerance: float,
) -> tuple[FloatArray, np.ndarray]:
    """Starts for stages 2-4 from the stage-1 results of every candidate, for T frames.

    Stage 1 fits each arm to its own direction and elbow targets: its objective is a sum
    of one term per arm, so the best stage-1 configuration takes each arm from the
    candidate that fitted *that arm* best. That combination is always kept. An arm's
    stage-1 fit does not decide everything: the palm (stage 3) and the joint refinement
    (stage 4) may prefer another branch that fits the arm about as well (a nearly straight
    arm's twist, an elbow-up/elbow-down pair). So up to ``branches - 1`` alternatives per
    arm are kept too, each within ``tolerance`` of that arm's best stage-1 cost and at
    least :data:`BRANCH_DISTINCT_RAD` from the branches already kept (max joint gap), each
    paired with the other arm's best. Most frames keep one start: the six candidates
    converge to the same branch, and refining six copies of it would be wasted work.

    Args:
        q: (T, C, A) stage-1 configurations of C candidates.
        side_cost: (T, C, H) each arm's stage-1 cost (with any tie-break already added).
        valid: (T, C) candidates whose stage-1 result is finite and within limits.
        side_mask: (H, A) joints of each arm.
        q_ref: (A,) reference configuration (the joints of an inactive arm).
        branches: branches kept per arm (≥ 1).
        tolerance: stage-1 cost gap of an alternative [cost].

    Returns:
        starts (T, B, A) with B = 1 + H (branches - 1), and used (T, B): which starts exist
        (the first exists where any candidate is valid).
    """
    T, C, A = q.shape
    H = side_mask.shape[0]
    cost = np.where(valid[..., None], side_cost, np.inf)
    order = np.argsort(cost, axis=1, kind="stable")  # (T, C, H): best first, ties by index
    frames = np.arange(T)
    base = np.broadcast_to(q_ref, (T, A)).copy()
    for side in range(H):
        mask = side_mask[side]
        base[:, mask] = q[frames, order[:, 0, side]][:, mask]
    starts = [base]
    used = [valid.any(axis=1)]
    for side in range(H):
        mask = side_mask[side]
        best = order[:, 0, side]
        limit = cost[frames, best, side] + tolerance
        kept = [q[frames, best][:, mask]]  # (T, a) per kept branch
        for _ in range(branches - 1):
            pick = np.full(T, -1)
            for j in range(1, C):
                cand = order[:, j, side]
                q_cand = q[frames, cand][:, mask]
                ok = (pick < 0) & np.isfinite(cost[frames, cand, side])
                ok &= cost[frames, cand, side] <= limit
                for q_kept in kept:
                    ok &= np.max(np.abs(q_cand - q_kept), axis=1) > BRANCH_DISTINCT_RAD
                pick = np.where(ok, cand, pick)
            alternative = base.copy()
            alternative[:, mask] = q[frames, np.maximum(pick, 0)][:, mask]
            kept.append(np.where((pick >= 0)[:, None], alternative[:, mask], np.nan))
            starts.append(alternative)
            used.append(pick >= 0)
    return np.stack(starts, axis=1), np.stack(used, axis=1)
