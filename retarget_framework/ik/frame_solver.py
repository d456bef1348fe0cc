"""The per-frame template solver: each frame's candidates run through the four stages of
:mod:`retarget_framework.ik.schedule`; a concrete solver implements only
:meth:`FrameIKSolver.run_stage`."""

from __future__ import annotations

from abc import abstractmethod
from typing import Any, NamedTuple

import numpy as np

from retarget_framework.continuity import keep_candidates
from retarget_framework.errors import SolverError
from retarget_framework.ik.config import SolverConfig
from retarget_framework.ik.parallel import ChunkedIKSolver
from retarget_framework.ik.schedule import (
    BRANCH_DISTINCT_RAD,
    COST_TIE,
    STAGE_NAMES,
    TIE_BREAK_PER_RAD2,
    Stage,
    branch_starts,
    plan_stages,
    within_limits,
)
from retarget_framework.ik.starts import StartLibrary
from retarget_framework.objective import FrameObjective
from retarget_framework.objective_terms import FrameTargets, frame_targets
from retarget_framework.progress import progress
from retarget_framework.robot import RobotKinematics
from retarget_framework.types import N_HANDS, FloatArray, GeometricTargets, IKCandidates, IKResult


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
