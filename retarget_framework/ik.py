"""The four-stage, multi-candidate, frame-independent IK schedule shared by all solvers.

Paper, section V-D: (1) each active arm to its direction and elbow targets, (2) bilateral
refinement with the wrist relations, (3) palm orientation from the stage-2 arm, (4) joint
refinement of the full objective. Every frame starts from the robot's reference
configuration; several initialization candidates are tried and the valid one with the
lowest residual is kept. Inactive arms stay at the reference.

A concrete solver implements one method, :meth:`FrameIKSolver.run_stage`: move the free
joints to lower the stage's objective within the joint limits.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import multiprocessing
import os
import time
import weakref
from abc import abstractmethod
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from threadpoolctl import threadpool_limits

from retarget_framework.continuity import apply_continuity, check_continuity, keep_candidates
from retarget_framework.errors import ConfigError, SolverError
from retarget_framework.geometry import unit
from retarget_framework.lifeline import Lifeline
from retarget_framework.objective import FrameObjective
from retarget_framework.objective_terms import (
    ALL_TERMS,
    ARM_TERMS,
    FrameTargets,
    ObjectiveWeights,
    frame_targets,
)
from retarget_framework.progress import progress
from retarget_framework.ranges import anything, at_least, ranges
from retarget_framework.robot import RobotKinematics
from retarget_framework.stages.ik_solver import IKSolver
from retarget_framework.threads import single_threaded
from retarget_framework.types import (
    N_HANDS,
    FloatArray,
    GeometricTargets,
    IKCandidates,
    IKResult,
)
from retarget_framework.wrist_fade import FADE_FRAMES, check_fade_frames, fade_wrists, wrist_joints

log = logging.getLogger(__name__)

STAGE_NAMES = ("arm", "bilateral", "palm", "full")
WARM_UP_WAIT_S = 300.0  # longest wait for the warm-up helper before solving without it [s]
LIMIT_SLACK_RAD = 1e-9  # a candidate further outside the limits than this is invalid [rad]
TIE_BREAK_PER_RAD2 = 1e-6  # preference for configurations near the reference [cost / rad²]
COST_TIE = 1e-9  # candidates within this of the best cost are ties [cost]
BRANCH_DISTINCT_RAD = 0.05  # stage-1 arms closer than this (max joint gap) are one branch
DISTAL_DISTINCT_RAD = 0.5  # palm-stage starts at least this far apart (max wrist joint gap)
DISTAL_CANDIDATES = 64  # library entries nearest the palm target searched for alternatives


@ranges(
    candidates=at_least(1, "starts per frame, at most library_size"),
    library_size=at_least(1, "joint-space samples"),
    max_iterations=at_least(1, "iterations per stage"),
    tolerance=at_least(0.0, "[cost]"),
    screen_tolerance=at_least(0.0, "[cost]"),
    branches=at_least(1, "branches per side"),
    branch_tolerance=at_least(0.0, "[cost]"),
    distal_starts=at_least(1, "palm-stage starts per branch"),
    seed=anything("any integer seed"),
    workers=at_least(0, "processes; 0 = automatic"),
    continuity_weight=at_least(0.0, "[cost / rad²]"),
    continuity_candidates=at_least(1, "configurations kept per frame"),
    continuity_tolerance=at_least(0.0, "relative residual"),
    wrist_fade_frames=at_least(0, "[frames]; 0 = off"),
)
@dataclass
class SolverConfig:
    """Settings every frame-wise solver shares (``solver.*`` on the command line).

    Attributes:
        weights: the λ of eq. (14).
        candidates: initialization candidates per frame: the reference, then the nearest
            entries of the start library.
        library_size: joint-space samples per robot in the start library.
        max_iterations: iteration budget per stage.
        tolerance: stop when the cost decreases by less than this [cost].
        screen_tolerance: the same for stage 1, which runs from every candidate only to
            find each arm's branch (stages 2-4 refine the kept branches, stage 4 with all
            joints and terms at ``tolerance``), so it need not converge as tightly [cost].
        bilateral: run stage 2 (the bilateral relation) on bilateral frames.
        branches: arm branches per side carried past stage 1: the best stage-1 fit of
            each arm, plus up to ``branches - 1`` distinct alternatives per side whose
            stage-1 cost is within ``branch_tolerance`` of it (see :func:`branch_starts`).
        branch_tolerance: stage-1 cost gap within which an alternative branch is kept
            [cost]; 1e-3 ≈ a 1.8° direction residual.
        distal_starts: palm-stage starts per kept branch (:meth:`StartLibrary.distal_starts`):
            the nearest library wrist configuration and distinct alternatives.
        seed: seed of the start library (the same library for every frame).
        workers: processes solving frame chunks in parallel; 0 = automatic (one per
            available core, as long as every worker gets enough frames to pay for its
            start-up). Results do not depend on it.
        continuity: how each frame's configuration is chosen among its candidates:
            ``viterbi`` (the default: a dynamic programme over frames trades each
            candidate's residual against the joint-space step to its neighbours,
            :mod:`retarget_framework.continuity`) or ``none`` (the paper's per-frame
            lowest residual).
        continuity_weight: w of that trade [cost / rad²].
        continuity_candidates: distinct final configurations each frame keeps for it.
        continuity_tolerance: how much worse than its frame's best a candidate may fit
            and still be chosen, relative (plus 1e-4 cost, about a 0.6° direction
            residual). Where the frame's best fits its targets (residual ≈ 0) nothing
            worse is ever taken; where no configuration reaches them (an arm overhead
            beyond the robot's range, residual ~0.1) a continuous branch up to
            (1 + tolerance)× the best residual may be, because a 180° flip in one frame
            is not a motion an arm can make. On the demo's overhead sequence
            (hands_above_frame, placo) 4.0 gives truth upper arm 5.27° against 7.04° at
            1.0 and 11.56° without continuity.
        wrist_fade_frames: unseen-hand frames next to a seen one over which the wrist
            joints turn toward (or back from) the seen frame's, after the continuity
            selection (:mod:`retarget_framework.wrist_fade`); 0 = the wrist switches in
            the first frame the hand is seen.
    """

    weights: ObjectiveWeights = field(default_factory=ObjectiveWeights)
    candidates: int = 6
    library_size: int = 2048
    max_iterations: int = 40
    tolerance: float = 1e-10
    screen_tolerance: float = 1e-6
    bilateral: bool = True
    branches: int = 2
    branch_tolerance: float = 1e-3
    distal_starts: int = 2
    seed: int = 0
    workers: int = 0
    continuity: str = "viterbi"
    continuity_weight: float = 0.1
    continuity_candidates: int = 4
    continuity_tolerance: float = 4.0
    wrist_fade_frames: int = FADE_FRAMES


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


class StartLibrary:
    """Seeded samples of each arm's joint space with their geometry, for initialization.

    The paper evaluates several initialization candidates per frame. Random
    perturbations of the reference miss the right shoulder branch when the target is far
    from it, so candidates come from a library instead: ``size`` joint samples per side,
    drawn once per robot (the same for every frame, so frames stay independent and
    deterministic), with their segment directions and wrist-to-palm rotations. A frame's
    candidates are the reference plus the library entries nearest its targets.
    """

    def __init__(self, objective: FrameObjective, size: int, seed: int) -> None:
        robot = objective.robot
        rng = np.random.default_rng(seed)
        q_ref = robot.reference_commands[: robot.arm_dof]
        samples = rng.uniform(robot.arm_lower, robot.arm_upper, size=(size, robot.arm_dof))
        # Library configurations: proximal and distal joints sampled, so one FK pass gives
        # both the arm geometry and the wrist-to-palm rotation of every sample.
        self.q = samples
        self.q_ref = q_ref
        feats = robot.features_batch(samples)
        self.upper_arm = unit(feats.elbow - feats.shoulder)  # (S, H, 3)
        self.forearm = unit(feats.wrist - feats.elbow)
        self.elbow_rel = feats.elbow - feats.shoulder  # (S, H, 3) [m]
        self.wrist_rel = feats.wrist - feats.shoulder
        self._sq_upper_arm = np.sum(self.upper_arm**2, axis=-1)  # (S, H)
        self._sq_forearm = np.sum(self.forearm**2, axis=-1)
        self._sq_elbow_rel = np.sum(self.elbow_rel**2, axis=-1)
        self._sq_wrist_rel = np.sum(self.wrist_rel**2, axis=-1)
        wrist_rot = robot.frame_rotations_batch(samples, "wrist")  # (S, H, 3, 3)
        self.wrist_to_palm = np.swapaxes(wrist_rot, -1, -2) @ feats.palm_rotation
        self.shoulder_ref = robot.reference_features.shoulder  # (H, 3)
        self.objective = objective
        self.side_mask = objective.side_mask
        self.proximal = objective.proximal
        # Tie-break toward the reference so equivalent branches are chosen consistently.
        self.ref_distance = np.sum((samples - q_ref) ** 2, axis=1) * TIE_BREAK_PER_RAD2

    def proximal_starts(self, ft: FrameTargets, count: int) -> FloatArray:
        """(n ≤ count, A): the reference, then the nearest library arms, both sides."""

        def one(a: FloatArray | None) -> FloatArray | None:
            return None if a is None else a[None]

        order = self._nearest(
            one(ft.upper_arm),
            one(ft.forearm),
            one(ft.elbow_position),
            one(ft.wrist_position),
            count - 1,
            1,
        )
        return self._starts(order, ft.active[None], count)[0]

    def proximal_starts_batch(
        self, targets: GeometricTargets, count: int, start: int = 0, stop: int | None = None
    ) -> FloatArray:
        """:meth:`proximal_starts` of frames ``start:stop`` at once: (T, count, A)."""
        frames = slice(start, targets.frames if stop is None else stop)

        def part(a: FloatArray | None) -> FloatArray | None:
            return None if a is None else a[frames]

        order = self._nearest(
            part(targets.upper_arm_dir_robot),
            part(targets.forearm_dir_robot),
            part(targets.elbow_position_robot),
            part(targets.wrist_position_robot),
            count - 1,
            frames.stop - frames.start,
        )
        return self._starts(order, targets.active[frames], count)

    def _nearest(
        self,
        upper_arm: FloatArray | None,
        forearm: FloatArray | None,
        elbow: FloatArray | None,
        wrist: FloatArray | None,
        k: int,
        T: int,
    ) -> np.ndarray:
        """Library indices (T, k, H) of the k entries nearest each frame's targets (T, H, ·),
        nearest first; ties keep library order.

        ||l - t||² = |l|² - 2 l·t + |t|²: one matrix product per term instead of a (T, S, H, 3)
        difference, and |t|² is dropped (the same for every entry of a frame and side).
        """
        w = self.objective.weights
        terms = (
            (w.upper_arm, self._sq_upper_arm, self.upper_arm, upper_arm),
            (w.forearm, self._sq_forearm, self.forearm, forearm),
            (
                w.position,
                self._sq_elbow_rel,
                self.elbow_rel,
                None if elbow is None else elbow - self.shoulder_ref,
            ),
            (
                w.position,
                self._sq_wrist_rel,
                self.wrist_rel,
                None if wrist is None else wrist - self.shoulder_ref,
            ),
        )
        present = [(lam, sq, lib, tgt) for lam, sq, lib, tgt in terms if tgt is not None]
        S = self.q.shape[0]
        k = max(0, min(k, S))
        order = np.zeros((T, k, N_HANDS), dtype=np.int64)
        if k == 0:
            return order
        for h in range(N_HANDS):
            # Per side, every present term in one (T, 3m) @ (3m, S) product.
            const = self.ref_distance + sum(lam * sq[:, h] for lam, sq, _, _ in present)
            if present:
                lib = np.concatenate([lam * lib[:, h] for lam, _, lib, _ in present], axis=1)
                tgt = np.concatenate([tgt[:, h] for _, _, _, tgt in present], axis=1)
                cost = const[None, :] - 2.0 * (tgt @ lib.T)  # (T, S)
            else:
                cost = np.broadcast_to(const, (T, S))
            order[:, :, h] = nearest_entries(cost, k)
        return order

    def _starts(self, order: np.ndarray, active: np.ndarray, count: int) -> FloatArray:
        """(T, count, A) from library orders (T, S, H) and active arms (T, H)."""
        T = order.shape[0]
        starts = np.broadcast_to(self.q_ref, (T, count, self.q_ref.size)).copy()
        for side in range(N_HANDS):
            cols = np.flatnonzero(self.side_mask[side] & self.proximal)
            rows = np.flatnonzero(active[:, side])
            sub = starts[rows]
            sub[:, 1:, cols] = self.q[order[rows, :, side]][..., cols]
            starts[rows] = sub
        return starts

    def best_distal(self, q: FloatArray, ft: FrameTargets) -> FloatArray:
        """``q`` with each active side's distal joints set to the library entry whose
        wrist-to-palm rotation is nearest the one the palm target needs."""
        return self.distal_starts(q, ft, 1)[0]

    def distal_scores(
        self, wrist_rot: FloatArray, palm_rotation: FloatArray, side: int
    ) -> FloatArray:
        """(S,) rank of every library entry's wrist-to-palm rotation against the one the
        palm target ``palm_rotation`` (3, 3) needs from wrist rotation ``wrist_rot`` (3, 3):
        ||A - B||_F² = 6 - 2 tr(AᵀB), so the negative trace, plus the reference tie-break."""
        needed = wrist_rot.T @ palm_rotation
        return -np.einsum("ij,sij->s", needed, self.wrist_to_palm[:, side]) + self.ref_distance

    def distal_starts(self, q: FloatArray, ft: FrameTargets, count: int) -> list[FloatArray]:
        """Up to ``count`` starts for the palm stage from ``q`` (A,).

        The first is :meth:`best_distal`'s: each active side's wrist joints from the
        nearest library entry, where that fits the palm better than ``q`` already does.
        The others take each side's next library entry (among the
        :data:`DISTAL_CANDIDATES` nearest) at least :data:`DISTAL_DISTINCT_RAD` from the
        entries already used: a wrist near its pitch
        singularity has a valley of equivalent roll/yaw pairs, and the descent from one
        end of it can stop at a joint limit while the other end reaches the target.
        """
        wrist_rot = self.objective.rotations(q, "wrist")  # (H, 3, 3)
        first = q.copy()
        picks: list[list[int]] = [[] for _ in range(N_HANDS)]
        orders: list[np.ndarray | None] = [None] * N_HANDS
        for side in range(N_HANDS):
            if not ft.active[side] or ft.palm_weight[side] <= 0.0:
                continue
            order = nearest_entries(
                self.distal_scores(wrist_rot[side], ft.palm_rotation[side], side)[None]
            )[0]
            orders[side] = order
            picks[side].append(int(order[0]))
            cols = self.side_mask[side] & ~self.proximal
            candidate = first.copy()
            candidate[cols] = self.q[int(order[0]), cols]
            keep = self.objective.cost(first, ft, ("palm",))
            if self.objective.cost(candidate, ft, ("palm",)) < keep:
                first = candidate
        starts = [first]
        for _ in range(count - 1):
            alternative = first.copy()
            changed = False
            for side in range(N_HANDS):
                ranked = orders[side]
                if ranked is None:
                    continue
                cols = self.side_mask[side] & ~self.proximal
                used = self.q[picks[side]][:, cols]  # (k, d)
                gaps = np.max(np.abs(self.q[ranked][:, cols][:, None] - used[None]), axis=-1)
                distinct = np.flatnonzero(np.all(gaps > DISTAL_DISTINCT_RAD, axis=1))
                if distinct.size == 0:
                    continue
                entry = int(ranked[distinct[0]])
                picks[side].append(entry)
                alternative[cols] = self.q[entry, cols]
                changed = True
            if not changed:
                break
            starts.append(alternative)
        return starts


def nearest_entries(score: FloatArray, count: int = DISTAL_CANDIDATES) -> np.ndarray:
    """(N, k ≤ count) library indices of the lowest scores of (N, S), lowest first, ties
    by index: the ranking both the per-frame and the batched solvers use."""
    N, S = score.shape
    k = min(count, S)
    if k < S:
        part = np.argpartition(score, k - 1, axis=1)[:, :k]  # unordered
        part.sort(axis=1)  # index order first, so the stable sort breaks ties by index
    else:
        part = np.broadcast_to(np.arange(S), (N, S)).copy()
    rank = np.argsort(np.take_along_axis(score, part, axis=1), axis=1, kind="stable")
    return np.take_along_axis(part, rank, axis=1)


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


_WORKER_STATE: tuple[ChunkedIKSolver, RobotKinematics] | None = None


def available_cores() -> int:
    """Cores this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def _init_worker(
    solver_ref: weakref.ReferenceType[ChunkedIKSolver], robot: RobotKinematics, lifeline: Lifeline
) -> None:
    """Pool initializer. The pool forks, so the worker's memory is a copy of the parent's
    (nothing is pickled): the solver, with the per-robot state built in
    :meth:`ChunkedIKSolver.setup`, is alive there. It is passed by weak reference so
    that the parent's pool does not keep its own solver alive (solver → pool → solver):
    dropping the solver shuts the workers down at once. The worker ends with its parent,
    however the parent ends (:mod:`retarget_framework.lifeline`)."""
    from retarget_framework import progress as progress_module

    global _WORKER_STATE
    lifeline.attach()
    solver = solver_ref()
    assert solver is not None, "the forked copy of the solver is alive in the worker"
    progress_module.set_enabled(False)
    threadpool_limits(limits=1)  # for the worker's lifetime (see solve)
    _WORKER_STATE = (solver, robot)


def _solve_chunk_in_worker(targets: GeometricTargets, start: int, stop: int) -> IKResult:
    """Pool task: frames ``start:stop`` of ``targets`` with the worker's solver."""
    assert _WORKER_STATE is not None, "the pool initializer sets the worker's solver"
    solver, robot = _WORKER_STATE
    return solver.solve_range(targets, robot, start, stop)


def _concatenate(parts: list[IKResult]) -> IKResult:
    stage = [p.stage_residuals for p in parts]
    return IKResult(
        q_arms=np.concatenate([p.q_arms for p in parts]),
        residual=np.concatenate([p.residual for p in parts]),
        converged=np.concatenate([p.converged for p in parts]),
        stage_residuals=(
            None if any(s is None for s in stage) else np.concatenate(stage)  # type: ignore[arg-type]
        ),
        fallback=np.concatenate(
            [
                p.fallback if p.fallback is not None else np.zeros(len(p.residual), bool)
                for p in parts
            ]
        ),
        candidates=concatenate_candidates([p.candidates for p in parts]),
    )


def concatenate_candidates(parts: list[IKCandidates | None]) -> IKCandidates | None:
    """The candidates of consecutive frame ranges as one (None if any range has none)."""
    if not parts or any(p is None for p in parts):
        return None
    kept = [p for p in parts if p is not None]
    return IKCandidates(
        q_arms=np.concatenate([p.q_arms for p in kept]),
        residual=np.concatenate([p.residual for p in kept]),
        converged=np.concatenate([p.converged for p in kept]),
        stage_residuals=np.concatenate([p.stage_residuals for p in kept]),
    )


class ChunkedIKSolver(IKSolver):
    """Frame-independent solver: any split of the frames gives the same result, so a long
    sequence is cut into contiguous chunks solved by a pool of forked processes.

    A subclass implements :meth:`solve_range`; the pool, the ``solver.workers`` option and
    the shared config checks live here.

    Attributes:
        config: the :class:`SolverConfig` (or a subclass).
        min_frames_per_worker: frames a worker must get before a second process pays for
            handing it work (pickling the targets and the result) under ``workers=0``.
            The pool is forked once and kept for the following sequences of the same
            robot and settings, so its start-up is paid once per run, not per sequence.
        chunks_per_worker: frame chunks handed to each process; more chunks balance
            frames of unequal cost, fewer keep a vectorised solver's batches large.
    """

    min_frames_per_worker = 16
    chunks_per_worker = 4

    def __init__(self, config: SolverConfig | None = None, **overrides: object) -> None:
        self._pool: ProcessPoolExecutor | None = None
        self._pool_key: tuple[object, ...] | None = None
        self.config = config if config is not None else SolverConfig()
        for key, value in overrides.items():
            if not hasattr(self.config, key):
                raise ConfigError(f"unknown solver option {key!r}")
            if key == "weights" and not isinstance(value, ObjectiveWeights):
                value = ObjectiveWeights(**dict(value))  # type: ignore[call-overload]
            setattr(self.config, key, value)
        self.check_config()

    def check_config(self) -> None:
        c = self.config
        for name, value, least in (
            ("max_iterations", c.max_iterations, 1),
            ("candidates", c.candidates, 1),
            ("library_size", c.library_size, 1),
            ("workers", c.workers, 0),
            ("branches", c.branches, 1),
            ("distal_starts", c.distal_starts, 1),
        ):
            if value < least:
                raise ConfigError(f"solver.{name} must be >= {least}, got {value}")
        if c.candidates > c.library_size:
            # The candidates are drawn from the start library (a numpy broadcast error in a
            # worker process before this check).
            raise ConfigError(
                f"solver.candidates={c.candidates} exceeds solver.library_size="
                f"{c.library_size}: the starts are drawn from the library; valid: candidates "
                "<= library_size"
            )
        for name, tol in (
            ("branch_tolerance", c.branch_tolerance),
            ("tolerance", c.tolerance),
            ("screen_tolerance", c.screen_tolerance),
        ):
            if not tol >= 0.0:
                raise ConfigError(f"solver.{name} must be >= 0, got {tol}")
        check_continuity(
            c.continuity, c.continuity_weight, c.continuity_candidates, c.continuity_tolerance
        )
        check_fade_frames(c.wrist_fade_frames)

    @abstractmethod
    def solve_range(
        self, targets: GeometricTargets, robot: RobotKinematics, start: int, stop: int
    ) -> IKResult:
        """The result of frames ``start:stop`` (each frame solved on its own)."""

    def prepare(self, robot: RobotKinematics) -> None:
        """Build per-robot state once per sequence (e.g. a Placo solver)."""

    def setup(self, robot: RobotKinematics) -> None:
        """Everything :meth:`solve_range` needs, built before the pool forks (shared)."""
        self.prepare(robot)

    def workers_for(self, frames: int) -> int:
        """Processes for a sequence of ``frames`` frames (``solver.workers``, 0 = auto)."""
        if multiprocessing.current_process().daemon or (
            "fork" not in multiprocessing.get_all_start_methods()
        ):
            return 1  # daemonic workers cannot fork; without fork state is not inherited
        if self.config.workers > 0:
            return max(1, min(self.config.workers, frames))
        return max(1, min(available_cores(), frames // self.min_frames_per_worker))

    def solve(self, targets: GeometricTargets, robot: RobotKinematics) -> IKResult:
        # Tiny A×A systems: library threads only add synchronisation (2 BLAS threads took
        # 1.9× the CPU of one); the cores go to the workers (retarget_framework.threads).
        # Entered here too, for solvers used outside the engine.
        with single_threaded():
            return self._solve(targets, robot)

    def _solve(self, targets: GeometricTargets, robot: RobotKinematics) -> IKResult:
        result = self._solve_frames(targets, robot)
        if self.config.continuity == "viterbi":

            def refine(frames: np.ndarray, starts: FloatArray) -> tuple[Any, Any, Any]:
                return self.refine(targets, robot, frames, starts)

            c = self.config
            result = apply_continuity(result, c.continuity_weight, c.continuity_tolerance, refine)
        if self.config.wrist_fade_frames > 0:
            seen = np.asarray(targets.active, dtype=bool)
            if targets.palm_weight is not None:
                seen = seen & (np.nan_to_num(targets.palm_weight) > 0.0)
            q = fade_wrists(result.q_arms, seen, wrist_joints(robot), self.config.wrist_fade_frames)
            result = dataclasses.replace(result, q_arms=q)
        return result

    @abstractmethod
    def refine(
        self,
        targets: GeometricTargets,
        robot: RobotKinematics,
        frames: np.ndarray,
        starts: FloatArray,
    ) -> tuple[FloatArray, FloatArray, np.ndarray]:
        """The schedule's last stage (every active joint, the full objective) on frames
        ``frames`` (N,) from ``starts`` (N, A): (q (N, A) within the limits, residual
        (N,) [cost], NaN where the result is not valid, converged (N,))."""

    def _solve_frames(self, targets: GeometricTargets, robot: RobotKinematics) -> IKResult:
        """Every frame solved on its own (in chunks over the worker pool)."""
        self.check_config()
        self.setup(robot)
        T = targets.frames
        workers = self.workers_for(T)
        if workers <= 1:
            return self.solve_range(targets, robot, 0, T)
        edges = np.linspace(0, T, min(T, workers * self.chunks_per_worker) + 1).round().astype(int)
        bounds = [(int(a), int(b)) for a, b in itertools.pairwise(edges) if b > a]
        if not self._pool_ready(robot, workers):
            # One frame in this process first: its compiled kernels (numba compiles on
            # first use) are then inherited by every forked worker, instead of each worker
            # compiling them again at once (a cold start cost 27 s more with 2 workers).
            self.solve_range(targets, robot, 0, 1)
        pool = self._pool_for(robot, workers)
        futures = [pool.submit(_solve_chunk_in_worker, targets, a, b) for a, b in bounds]
        try:
            parts = [
                f.result()
                for f in progress(
                    futures,
                    desc=f"ik {type(self).__name__} ({workers} workers)",
                    unit="chunk",
                    total=len(bounds),
                )
            ]
        except BaseException:
            # A failed or interrupted pool is not reused, and its workers stop now rather
            # than after the chunks they hold (Ctrl-C, SIGTERM: see ChunkedIKSolver.close).
            self.close(at_once=True)
            raise
        return _concatenate(parts)

    def warm_up(self, robot: RobotKinematics) -> None:
        """One round-trip frame (the robot's own forward kinematics as targets) through
        :meth:`solve_range` and the continuity's :meth:`refine`: every kernel either uses."""
        from retarget_framework.robot_check import round_trip_targets

        q, targets = round_trip_targets(robot, 1, 0)
        self.check_config()
        self.setup(robot)
        self.solve_range(targets, robot, 0, 1)
        if self.config.continuity == "viterbi":
            self.refine(targets, robot, np.zeros(1, dtype=np.int64), q)

    def _pool_key_for(self, robot: RobotKinematics, workers: int) -> tuple[int, int, str]:
        return (id(robot), workers, repr(self.config))

    def _pool_ready(self, robot: RobotKinematics, workers: int) -> bool:
        """Whether :meth:`_pool_for` would reuse the current pool (no fork)."""
        return self._pool is not None and self._pool_key == self._pool_key_for(robot, workers)

    def _pool_for(self, robot: RobotKinematics, workers: int) -> ProcessPoolExecutor:
        """The worker pool for ``robot`` and the current settings, forked on first use.

        Forking copies the solver after :meth:`setup`, so workers start with the robot
        model, objective and start library already built. A change of robot, settings or
        worker count replaces the pool (the old workers hold the old state).
        """
        key = self._pool_key_for(robot, workers)
        if self._pool is not None and self._pool_key == key:
            return self._pool
        self.close()
        context = multiprocessing.get_context("fork")
        # Made here, in the thread whose first submit forks the workers (ProcessPoolExecutor
        # forks them all then, from the submitting thread, under the fork start method).
        lifeline = Lifeline.for_pool(context)
        pool = ProcessPoolExecutor(
            workers,
            mp_context=context,
            initializer=_init_worker,
            initargs=(weakref.ref(self), robot, lifeline),
        )
        self._pool, self._pool_key, self._pool_lifeline = pool, key, lifeline
        self._pool_finalizer = weakref.finalize(self, pool.shutdown, wait=False)
        return pool

    def close(self, *, at_once: bool = False) -> None:
        """Stop the worker pool, if any (also done when the solver is garbage-collected
        and at interpreter exit). ``at_once``: end the workers now, abandoning the chunks
        they hold, instead of letting them finish their queued work first; the pool is
        joined either way, so no worker outlives the call."""
        pool, self._pool, self._pool_key = self._pool, None, None
        if pool is not None:
            self._pool_finalizer.detach()
            if at_once:
                self._pool_lifeline.stop.set()
            pool.shutdown(wait=True, cancel_futures=True)

    def __getstate__(self) -> dict[str, Any]:
        # Copies (deepcopy, pickling to a launcher) get no pool: processes do not copy.
        state = self.__dict__.copy()
        state.pop("_pool_finalizer", None)
        state.pop("_pool_lifeline", None)
        state["_pool"] = state["_pool_key"] = None
        return state


class FrameCandidates(NamedTuple):
    """One frame's kept candidates (NaN rows where fewer exist)."""

    q: FloatArray  # (K, A) [rad]
    residual: FloatArray  # (K,) [cost]
    converged: np.ndarray  # (K,) bool
    stage: FloatArray  # (K, 4) [cost]

    @classmethod
    def empty(cls, count: int, dof: int) -> FrameCandidates:
        return cls(
            np.full((count, dof), np.nan),
            np.full(count, np.nan),
            np.zeros(count, dtype=bool),
            np.full((count, len(STAGE_NAMES)), np.nan),
        )


class FrameIKSolver(ChunkedIKSolver):
    """Template: frames × candidates × stages, with the stage step left to the subclass."""

    def __init__(self, config: SolverConfig | None = None, **overrides: object) -> None:
        super().__init__(config, **overrides)
        self._state: tuple[Any, FrameObjective, StartLibrary] | None = None

    def _objective_and_library(self, robot: RobotKinematics) -> tuple[FrameObjective, StartLibrary]:
        """Built once per robot and setting (the library is the same for every frame)."""
        c = self.config
        key = (robot, c.library_size, c.seed, repr(c.weights))
        if self._state is None or self._state[0] != key:
            objective = FrameObjective(robot, c.weights)
            self._state = (key, objective, StartLibrary(objective, c.library_size, c.seed))
        return self._state[1], self._state[2]

    def setup(self, robot: RobotKinematics) -> None:
        self.prepare(robot)
        self._objective_and_library(robot)

    @abstractmethod
    def run_stage(
        self, objective: FrameObjective, q: FloatArray, ft: FrameTargets, stage: Stage
    ) -> tuple[FloatArray, bool]:
        """Lower the stage objective from ``q`` (A,), moving only ``stage.free``, in limits.

        Returns the new configuration and whether the stage met its tolerance within the
        iteration budget.
        """

    def solve_frame(
        self, objective: FrameObjective, ft: FrameTargets, library: StartLibrary
    ) -> tuple[FloatArray, float, bool, FloatArray, FrameCandidates]:
        """Best valid candidate: (q (A,), residual, converged, stage residuals (4,)), and
        the frame's ``solver.continuity_candidates`` distinct best (the best first).

        Stage 1 runs from every initialization candidate; stages 2-4 run from the arm
        branches :func:`branch_starts` keeps (per arm, the best stage-1 fit and close
        distinct alternatives). Among final configurations within :data:`COST_TIE` of the
        lowest cost, the one nearest the reference wins, so symmetric branches are
        resolved the same way on every frame.
        """
        robot = objective.robot
        q_ref = robot.reference_commands[: robot.arm_dof]
        stages = plan_stages(objective, ft, self.config.bilateral)
        first, rest = stages[0], stages[1:]

        q1 = np.array(  # (C, A): stage 1 from every candidate
            [
                self.run_stage(objective, q0, ft, first)[0]
                for q0 in library.proximal_starts(ft, self.config.candidates)
            ]
        )
        valid = within_limits(q1, robot)
        side_cost = np.zeros((len(q1), N_HANDS))
        for side in range(N_HANDS):
            one_side = ft._replace(active=np.arange(N_HANDS) == side)
            mask = objective.side_mask[side]
            for k, q in enumerate(q1):
                side_cost[k, side] = objective.cost(q, one_side, first.terms) + (
                    TIE_BREAK_PER_RAD2 * float(np.sum((q[mask] - q_ref[mask]) ** 2))
                )
        starts, used = branch_starts(
            q1[None],
            side_cost[None],
            valid[None],
            objective.side_mask,
            q_ref,
            self.config.branches,
            self.config.branch_tolerance,
        )
        best: tuple[FloatArray, float, FloatArray, bool] | None = None
        best_key = (np.inf, np.inf)
        palm_at = next(i for i, stage in enumerate(rest) if stage.name == "palm")
        finals: list[tuple[FloatArray, FloatArray, bool]] = []
        for q0, exists in zip(starts[0], used[0], strict=True):
            if not exists:
                continue
            q = q0.copy()
            per_stage = np.full(len(STAGE_NAMES), np.nan)
            per_stage[0] = objective.cost(q, ft)
            for stage in rest[:palm_at]:
                q, _ = self.run_stage(objective, q, ft, stage)
                per_stage[STAGE_NAMES.index(stage.name)] = objective.cost(q, ft)
            for q_palm in library.distal_starts(q, ft, self.config.distal_starts):
                per_variant = per_stage.copy()
                converged = False
                for stage in rest[palm_at:]:
                    q_palm, converged = self.run_stage(objective, q_palm, ft, stage)
                    per_variant[STAGE_NAMES.index(stage.name)] = objective.cost(q_palm, ft)
                finals.append((q_palm, per_variant, converged))
        K = self.config.continuity_candidates
        keys = np.full(len(finals), np.inf)
        best_at = -1
        for i, (q, per_stage, converged) in enumerate(finals):
            if not within_limits(q, robot):
                continue
            cost = float(per_stage[STAGE_NAMES.index(stages[-1].name)])  # the final q's cost
            # Rank by the objective plus the pull toward the reference: candidates that fit
            # the targets equally well (a straight arm's free twist) resolve like every frame.
            dist = float(np.sum((q - q_ref) ** 2))
            key = (cost + TIE_BREAK_PER_RAD2 * dist, dist)
            keys[i] = key[0] if np.isfinite(key[0]) else np.inf
            if (
                best is None
                or key[0] < best_key[0] - COST_TIE
                or (key[0] <= best_key[0] + COST_TIE and key[1] < best_key[1])
            ):
                best = (np.clip(q, robot.arm_lower, robot.arm_upper), cost, per_stage, converged)
                best_key = key
                best_at = i
        cands = FrameCandidates.empty(K, robot.arm_dof)
        if best is None or not np.isfinite(best[1]):
            # Every candidate failed, or the frame's targets are not finite: one bad frame
            # must not abort the sequence. It holds the reference configuration, flagged
            # (converged False, NaN residual); solve_range marks it as a fallback frame.
            return q_ref.copy(), float("nan"), False, np.full(len(STAGE_NAMES), np.nan), cands
        kept = keep_candidates(
            np.array([f[0] for f in finals]), keys, K, BRANCH_DISTINCT_RAD, best_at
        )
        for slot, i in enumerate(kept):
            if i >= 0:
                q, per_stage, converged = finals[i]
                cands.q[slot] = np.clip(q, robot.arm_lower, robot.arm_upper)
                cands.residual[slot] = per_stage[STAGE_NAMES.index(stages[-1].name)]
                cands.converged[slot] = converged
                cands.stage[slot] = per_stage
        return best[0], best[1], best[3], best[2], cands

    def refine(
        self,
        targets: GeometricTargets,
        robot: RobotKinematics,
        frames: np.ndarray,
        starts: FloatArray,
    ) -> tuple[FloatArray, FloatArray, np.ndarray]:
        self.prepare(robot)
        objective, _ = self._objective_and_library(robot)
        q_out = np.empty((len(frames), robot.arm_dof))
        residual = np.full(len(frames), np.nan)
        converged = np.zeros(len(frames), dtype=bool)
        for i, (t, q0) in enumerate(zip(frames, starts, strict=True)):
            ft = frame_targets(targets, int(t))
            full = plan_stages(objective, ft, self.config.bilateral)[-1]
            q, converged[i] = self.run_stage(objective, np.asarray(q0, dtype=np.float64), ft, full)
            q_out[i] = np.clip(q, robot.arm_lower, robot.arm_upper)
            if within_limits(q, robot):
                residual[i] = objective.cost(q_out[i], ft)
        return q_out, residual, converged

    def solve_range(
        self, targets: GeometricTargets, robot: RobotKinematics, start: int, stop: int
    ) -> IKResult:
        self.prepare(robot)
        objective, library = self._objective_and_library(robot)
        T = stop - start
        q = np.empty((T, robot.arm_dof))
        residual = np.empty(T)
        converged = np.zeros(T, dtype=bool)
        stage_res = np.empty((T, len(STAGE_NAMES)))
        per_frame: list[FrameCandidates] = []
        frames = range(start, stop)
        for i, t in enumerate(progress(frames, desc=f"ik {type(self).__name__}", unit="frame")):
            try:
                q[i], residual[i], converged[i], stage_res[i], cands = self.solve_frame(
                    objective, frame_targets(targets, t), library
                )
            except SolverError as exc:
                raise SolverError(f"sequence {targets.sequence!r}, frame {t}: {exc}") from exc
            per_frame.append(cands)
        return IKResult(
            q_arms=q,
            residual=residual,
            converged=converged,
            stage_residuals=stage_res,
            fallback=~np.isfinite(residual),
            candidates=IKCandidates(
                q_arms=np.array([c.q for c in per_frame]).reshape(T, -1, robot.arm_dof),
                residual=np.array([c.residual for c in per_frame]).reshape(T, -1),
                converged=np.array([c.converged for c in per_frame]).reshape(T, -1),
                stage_residuals=np.array([c.stage for c in per_frame]).reshape(
                    T, -1, len(STAGE_NAMES)
                ),
            ),
        )


class BackgroundWarmUp:
    """:meth:`IKSolver.warm_up` in a forked helper process, started at the beginning of a
    run (:func:`start_warm_up`). The helper writes the compiled kernels to the cache and
    exits; it ends with its parent (:mod:`retarget_framework.lifeline`) and any failure in
    it is ignored (it is an optimisation: the solving compiles what it lacks itself)."""

    def __init__(self, process: Any) -> None:
        self.process = process

    def wait(self, timeout_s: float = WARM_UP_WAIT_S) -> None:
        """Before the first solve: let the helper finish (what it compiles, the solve
        would compile again otherwise); a helper past ``timeout_s`` is stopped."""
        start = time.perf_counter()
        self.process.join(min(timeout_s, 1.0))
        if self.process.is_alive():
            log.info(
                "the solver's compiled kernels are being built (the first run after an "
                "install, or after an upgrade, compiles them once; later runs load them)"
            )
            self.process.join(timeout_s)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join()
        waited = time.perf_counter() - start
        if waited > 1.0:
            log.info("waited %.0f s for the solver's kernels to compile", waited)


def _warm_up_in_helper(
    solver: IKSolver, robot: RobotKinematics, lifeline: Lifeline
) -> None:  # pragma: no cover - runs in the forked helper
    lifeline.attach()
    try:
        with single_threaded():
            solver.warm_up(robot)
    except BaseException:
        os._exit(1)
    os._exit(0)


def start_warm_up(
    solver: IKSolver, robot: Callable[[], RobotKinematics]
) -> BackgroundWarmUp | None:
    """Fork the warm-up helper for ``solver`` on the robot ``robot()`` returns, where the
    solver has a warm-up and forking is possible (else ``None``: the solving compiles what
    it needs when it needs it)."""
    own = getattr(type(solver), "warm_up", None)
    if own is None or own is IKSolver.warm_up:
        return None
    if multiprocessing.current_process().daemon or (
        "fork" not in multiprocessing.get_all_start_methods()
    ):
        return None
    kinematics = robot()
    context = multiprocessing.get_context("fork")
    lifeline = Lifeline.for_pool(context)
    process = context.Process(
        target=_warm_up_in_helper, args=(solver, kinematics, lifeline), daemon=True
    )
    process.start()
    return BackgroundWarmUp(process)
