"""``batched``: the four-stage projected Levenberg-Marquardt of ``pinocchio``, vectorised
over every frame × initialization candidate of a sequence at once.

Frames are independent and all start from the same candidates, so the per-frame solve
is a map over rows ``(frame, candidate)``. This solver runs that map as array operations:

- :class:`~retarget_framework.batch_objective.BatchObjective` is the objective every
  solver evaluates, with a leading row axis (the per-frame solvers' ``FrameObjective`` is
  its one-row case): one compiled kernel per row (forward kinematics and analytic
  Jacobians, residuals, the LM's normal equations);
- :func:`_lm_stage` is :meth:`PinocchioSolver.run_stage
  <retarget_plugins.solvers.pinocchio_solver.PinocchioSolver.run_stage>` row-wise: the same
  damping schedule, active set at the limits, projection and stopping rules, with rows
  leaving the batch as they stop. Joints a row may not move get an identity row in the
  normal equations, so their step is exactly zero and the free block solves the same
  system as the per-frame solver;
- candidates, the palm start, the "per-arm best" combined start and the tie-break toward
  the reference follow :class:`~retarget_framework.ik.frame_solver.FrameIKSolver`
  exactly.

Results agree with ``pinocchio`` frame by frame up to floating-point summation order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from retarget_framework.batch_kinematics import frame_index
from retarget_framework.batch_objective import BatchObjective, RowTargets, finite_targets
from retarget_framework.continuity import keep_candidates
from retarget_framework.ik.config import SolverConfig
from retarget_framework.ik.parallel import ChunkedIKSolver, concatenate_candidates
from retarget_framework.ik.schedule import (
    BRANCH_DISTINCT_RAD,
    COST_TIE,
    STAGE_NAMES,
    TIE_BREAK_PER_RAD2,
    branch_starts,
    stage_tolerance,
    within_limits,
)
from retarget_framework.ik.starts import DISTAL_DISTINCT_RAD, StartLibrary, nearest_entries
from retarget_framework.objective import FrameObjective
from retarget_framework.objective_terms import ALL_TERMS, ARM_TERMS
from retarget_framework.robot import RobotKinematics
from retarget_framework.types import (
    N_HANDS,
    FloatArray,
    GeometricTargets,
    IKCandidates,
    IKResult,
)
from retarget_plugins.solvers.pinocchio_solver import (
    DAMPING_INITIAL,
    DAMPING_MAX,
    DAMPING_MIN,
    STEP_TOLERANCE_RAD,
)

AT_LIMIT_RAD = 1e-12  # a joint this close to a bound is "at" it (as in ``pinocchio``) [rad]
CHUNK_FRAMES = 256  # frames solved together: bounds memory, keeps arrays in cache
STAGE_TERMS = {
    "arm": ARM_TERMS,
    "bilateral": (*ARM_TERMS, "bilateral"),
    "palm": ("palm",),
    "full": ALL_TERMS,
}


@dataclass
class BatchedSolverConfig(SolverConfig):
    """``+solver=batched``: :class:`SolverConfig` (same stages, candidates, limits)."""

    _target_: str = "retarget_plugins.solvers.batched.BatchedSolver"


# -- the solver --------------------------------------------------------------------------
class BatchedSolver(ChunkedIKSolver):
    """Every frame × candidate of a sequence solved together (see the module docstring).

    Attributes:
        config: the :class:`BatchedSolverConfig`.
    """

    # A split repeats the per-iteration overhead in each process, yet halves pay already at
    # demo lengths (~97 frames a sequence; benchmarks/run.py, "Measured").
    min_frames_per_worker = 32
    chunks_per_worker = 1  # whole halves: per-iteration overhead is per batch, not per row

    def __init__(self, **config: object) -> None:
        config.pop("_target_", None)
        super().__init__(BatchedSolverConfig(), **config)
        self._cache: tuple[object, BatchObjective, StartLibrary] | None = None

    def _prepared(self, robot: RobotKinematics) -> tuple[BatchObjective, StartLibrary]:
        """The batched objective and the start library, built once per robot and setting."""
        c = self.config
        key = (robot, c.library_size, c.seed, repr(c.weights))
        if self._cache is None or self._cache[0] != key:
            frame_objective = FrameObjective(robot, c.weights)
            library = StartLibrary(frame_objective, c.library_size, c.seed)
            self._cache = (key, BatchObjective(robot, c.weights), library)
        return self._cache[1], self._cache[2]

    def setup(self, robot: RobotKinematics) -> None:
        self._prepared(robot)

    def solve_range(
        self, targets: GeometricTargets, robot: RobotKinematics, start: int, stop: int
    ) -> IKResult:
        objective, library = self._prepared(robot)
        parts = [
            self._solve_chunk(objective, library, targets, a, min(a + CHUNK_FRAMES, stop))
            for a in range(start, stop, CHUNK_FRAMES)
        ]
        return IKResult(
            q_arms=np.concatenate([p.q_arms for p in parts]),
            residual=np.concatenate([p.residual for p in parts]),
            converged=np.concatenate([p.converged for p in parts]),
            stage_residuals=np.concatenate([p.stage_residuals for p in parts]),
            fallback=np.concatenate([p.fallback for p in parts]),
            candidates=concatenate_candidates([p.candidates for p in parts]),
        )

    def refine(
        self,
        targets: GeometricTargets,
        robot: RobotKinematics,
        frames: np.ndarray,
        starts: FloatArray,
    ) -> tuple[FloatArray, FloatArray, np.ndarray]:
        objective, library = self._prepared(robot)
        # Rows of the requested frames only: refine is called once per step of the carried
        # chains, and rows for the whole sequence each time would cost O(T) per call.
        rows_rt = RowTargets.from_targets(targets, self.config.weights, frames)
        q, per_stage, converged = self._run_stages(
            objective,
            library,
            rows_rt,
            np.asarray(starts, dtype=np.float64),
            np.arange(len(frames)),
            ("full",),
        )
        valid = within_limits(q, robot) & finite_targets(targets, 0, targets.frames)[frames]
        residual = np.where(valid, per_stage[:, STAGE_NAMES.index("full")], np.nan)
        return np.clip(np.nan_to_num(q), robot.arm_lower, robot.arm_upper), residual, converged

    def _solve_chunk(
        self,
        objective: BatchObjective,
        library: StartLibrary,
        targets: GeometricTargets,
        start: int,
        stop: int,
    ) -> IKResult:
        robot = objective.robot
        c = self.config
        frame_rt = RowTargets.from_targets(targets, c.weights).take(np.arange(start, stop))
        T = stop - start
        A = robot.arm_dof
        lo, hi = robot.arm_lower, robot.arm_upper
        q_ref = robot.reference_commands[:A]

        # Stage 1 from every candidate, then the arm branches worth refining
        # (FrameIKSolver.solve_frame and ik.schedule.branch_starts).
        starts = library.proximal_starts_batch(targets, c.candidates, start, stop)
        C = starts.shape[1]
        rows_frame = np.repeat(np.arange(T), C)
        q1, _, _ = self._run_stages(
            objective, library, frame_rt, starts.reshape(T * C, A), rows_frame, ("arm",)
        )
        side_cost = np.empty((T * C, N_HANDS))
        for side in range(N_HANDS):
            mask = library.side_mask[side]
            side_rt = _single_side(frame_rt, side).take(rows_frame)
            side_cost[:, side] = objective.cost(np.nan_to_num(q1), side_rt, ARM_TERMS)
            side_cost[:, side] += TIE_BREAK_PER_RAD2 * np.sum((q1[:, mask] - q_ref[mask]) ** 2, 1)
        branch, used = branch_starts(
            q1.reshape(T, C, A),
            side_cost.reshape(T, C, N_HANDS),
            within_limits(q1, robot).reshape(T, C),
            library.side_mask,
            q_ref,
            c.branches,
            c.branch_tolerance,
        )
        frame_of, slot = np.nonzero(used)  # the starts that exist, frame-major
        q_2, per_2, _ = self._run_stages(
            objective, library, frame_rt, branch[frame_of, slot], frame_of, ("bilateral",)
        )
        per_2[:, 0] = objective.cost(branch[frame_of, slot], frame_rt.take(frame_of))
        # Palm-stage starts per branch (StartLibrary.distal_starts), then stages 3-4.
        V = c.distal_starts
        distal, has = self._distal_starts(objective, library, q_2, frame_rt.take(frame_of), V)
        variant, row = np.nonzero(has)  # (variant, branch row) pairs that exist
        order = np.lexsort((variant, row))  # branch row first: the per-frame loop's order
        variant, row = variant[order], row[order]
        q_b, per_b, conv_b = self._run_stages(
            objective,
            library,
            frame_rt,
            distal[variant, row],
            frame_of[row],
            ("palm", "full"),
            distal_ready=True,
        )
        per_b[:, :2] = per_2[row, :2]
        frame_of = frame_of[row]
        slot = slot[row] * V + variant
        B = branch.shape[1] * V
        q_all = np.full((T, B, A), np.nan)
        per_all = np.full((T, B, len(STAGE_NAMES)), np.nan)
        conv_all = np.zeros((T, B), dtype=bool)
        valid_all = np.zeros((T, B), dtype=bool)
        q_all[frame_of, slot], per_all[frame_of, slot] = q_b, per_b
        conv_all[frame_of, slot] = conv_b
        valid_all[frame_of, slot] = within_limits(q_b, robot)
        cost_all = np.where(valid_all, per_all[..., STAGE_NAMES.index("full")], np.inf)
        # Sequential selection over the starts, as the per-frame template does.
        best = np.full(T, -1)
        best_cost = np.full(T, np.inf)
        best_dist = np.full(T, np.inf)
        for k in range(B):
            key1 = np.sum((np.nan_to_num(q_all[:, k]) - q_ref) ** 2, axis=-1)
            key0 = cost_all[:, k] + TIE_BREAK_PER_RAD2 * key1  # as FrameIKSolver.solve_frame
            better = valid_all[:, k] & (
                (best < 0)
                | (key0 < best_cost - COST_TIE)
                | ((key0 <= best_cost + COST_TIE) & (key1 < best_dist))
            )
            best = np.where(better, k, best)
            best_cost = np.where(better, key0, best_cost)
            best_dist = np.where(better, key1, best_dist)
        # A frame without a valid candidate, or with non-finite targets (NaN cost), holds
        # the reference configuration, flagged, as in FrameIKSolver.solve_frame: one bad
        # frame must not abort the sequence.
        fallback = (best < 0) | ~np.isfinite(best_cost) | ~finite_targets(targets, start, stop)
        idx = np.arange(T)
        pick = np.maximum(best, 0)
        q_out = np.where(fallback[:, None], q_ref, np.clip(q_all[idx, pick], lo, hi))
        return IKResult(
            q_arms=q_out,
            residual=np.where(fallback, np.nan, cost_all[idx, pick]),
            converged=conv_all[idx, pick] & ~fallback,
            stage_residuals=np.where(fallback[:, None], np.nan, per_all[idx, pick]),
            fallback=fallback,
            candidates=self._candidates(q_all, cost_all, conv_all, per_all, best, fallback, robot),
        )

    def _candidates(
        self,
        q_all: FloatArray,
        cost_all: FloatArray,
        conv_all: np.ndarray,
        per_all: FloatArray,
        best: np.ndarray,
        fallback: np.ndarray,
        robot: RobotKinematics,
    ) -> IKCandidates:
        """Each frame's ``solver.continuity_candidates`` distinct best (the frame's own
        choice first), as :meth:`FrameIKSolver.solve_frame` keeps them."""
        T, _, A = q_all.shape
        K = self.config.continuity_candidates
        q_ref, lo, hi = robot.reference_commands[:A], robot.arm_lower, robot.arm_upper
        dist = np.sum((np.nan_to_num(q_all) - q_ref) ** 2, axis=-1)
        keys = np.where(np.isfinite(cost_all), cost_all + TIE_BREAK_PER_RAD2 * dist, np.inf)
        out = IKCandidates(
            q_arms=np.full((T, K, A), np.nan),
            residual=np.full((T, K), np.nan),
            converged=np.zeros((T, K), dtype=bool),
            stage_residuals=np.full((T, K, len(STAGE_NAMES)), np.nan),
        )
        for t in np.flatnonzero(~fallback):
            kept = keep_candidates(q_all[t], keys[t], K, BRANCH_DISTINCT_RAD, int(best[t]))
            ok = kept >= 0
            out.q_arms[t, ok] = np.clip(q_all[t, kept[ok]], lo, hi)
            out.residual[t, ok] = cost_all[t, kept[ok]]
            out.converged[t, ok] = conv_all[t, kept[ok]]
            out.stage_residuals[t, ok] = per_all[t, kept[ok]]
        return out

    def _run_stages(
        self,
        objective: BatchObjective,
        library: StartLibrary,
        frame_rt: RowTargets,
        q0: FloatArray,
        rows_frame: np.ndarray,
        names: tuple[str, ...],
        distal_ready: bool = False,
    ) -> tuple[FloatArray, FloatArray, np.ndarray]:
        """Stages ``names`` of the schedule from starts q0 (N, A) of frames ``rows_frame``
        (N,); (q, cost after each stage (N, 4), NaN for stages not run, converged)."""
        rt = frame_rt.take(rows_frame)
        q = q0.copy()
        N = q.shape[0]
        per_stage = np.full((N, len(STAGE_NAMES)), np.nan)
        converged = np.zeros(N, dtype=bool)
        active_joints = (rt.active[:, :, None] & library.side_mask[None]).any(axis=1)  # (N, A)
        proximal = library.proximal
        bilateral_rows = (rt.w_bilateral_x > 0.0) | (rt.w_bilateral_y > 0.0)
        if not self.config.bilateral:
            bilateral_rows = np.zeros(N, dtype=bool)
        # plan_stages: bilateral frames have stage 2 when the bilateral weight is positive.
        bil_frames = np.asarray(rt.active.all(axis=1)) & bilateral_rows
        for name in names:
            k = STAGE_NAMES.index(name)
            if name == "arm" or name == "bilateral":
                free = active_joints & proximal
            elif name == "palm":
                free = active_joints & ~proximal
            else:
                free = active_joints
            rows = np.flatnonzero(bil_frames) if name == "bilateral" else np.arange(N)
            if rows.size == 0:
                continue
            if name == "palm" and not distal_ready:
                q[rows] = self._distal_starts(objective, library, q[rows], rt.take(rows), 1)[0][0]
            q[rows], converged[rows] = _lm_stage(
                objective,
                q[rows],
                rt.take(rows),
                STAGE_TERMS[name],
                free[rows],
                self.config.max_iterations,
                stage_tolerance(self.config, name),
            )
            if name != "arm":  # stage 1's cost is taken after the branch choice
                per_stage[rows, k] = objective.cost(q[rows], rt.take(rows))
        return q, per_stage, converged

    @staticmethod
    def _distal_starts(
        objective: BatchObjective,
        library: StartLibrary,
        q: FloatArray,
        rt: RowTargets,
        count: int,
    ) -> tuple[FloatArray, np.ndarray]:
        """:meth:`StartLibrary.distal_starts` for rows (N, A): starts (count, N, A) and which
        exist (count, N); the first always does."""
        poses = objective.kinematics.poses(q)
        N = q.shape[0]
        first = q.copy()
        ranked: list[tuple[np.ndarray, np.ndarray] | None] = [None] * N_HANDS
        for side in range(N_HANDS):
            rows = np.flatnonzero(rt.active[:, side] & (rt.w_palm[:, side] > 0.0))
            if rows.size == 0:
                continue
            wrist_rot = poses.rotation[rows, frame_index("wrist", side)]
            needed = np.swapaxes(wrist_rot, -1, -2) @ rt.palm_rotation[rows, side]  # (n, 3, 3)
            library_rot = library.wrist_to_palm[:, side].reshape(-1, 9)  # (S, 9)
            score = -(needed.reshape(-1, 9) @ library_rot.T) + library.ref_distance
            order = nearest_entries(score)  # (n, k)
            ranked[side] = (rows, order)
            cols = library.side_mask[side] & ~library.proximal
            candidate = first[rows].copy()
            candidate[:, cols] = library.q[order[:, 0]][:, cols]
            sub = rt.take(rows)
            keep = objective.cost(first[rows], sub, ("palm",))
            better = objective.cost(candidate, sub, ("palm",)) < keep
            first[rows[better]] = candidate[better]
        starts = [first]
        exists = [np.ones(N, dtype=bool)]
        picks: list[list[np.ndarray]] = [
            [] if r is None else [r[1][:, 0]] for r in ranked
        ]  # per side: entries used so far, (n,) each
        for _ in range(count - 1):
            alternative = first.copy()
            changed = np.zeros(N, dtype=bool)
            for side in range(N_HANDS):
                entry_rows = ranked[side]
                if entry_rows is None:
                    continue
                rows, order = entry_rows
                cols = library.side_mask[side] & ~library.proximal
                cand = library.q[order][:, :, cols]  # (n, k, d)
                distinct = np.ones(order.shape, dtype=bool)
                for used in picks[side]:
                    gap = np.max(np.abs(cand - library.q[used][:, None, cols]), axis=-1)
                    distinct &= gap > DISTAL_DISTINCT_RAD
                found = np.asarray(distinct.any(axis=1))
                entry = order[np.arange(rows.size), np.argmax(distinct, axis=1)]
                entry = np.where(found, entry, picks[side][0])  # no alternative: reuse
                picks[side].append(entry)
                block = alternative[rows]
                block[found[:, None] & cols[None]] = library.q[entry[found]][:, cols].reshape(-1)
                alternative[rows] = block
                changed[rows[found]] = True
            starts.append(alternative)
            exists.append(changed)
        return np.stack(starts), np.stack(exists)

    def __repr__(self) -> str:
        c = self.config
        return (
            f"BatchedSolver(candidates={c.candidates}, max_iterations={c.max_iterations}, "
            f"bilateral={c.bilateral}, workers={c.workers}, weights={c.weights})"
        )


def _single_side(rt: RowTargets, side: int) -> RowTargets:
    """Targets of one arm only (the other arm's and the bilateral terms weigh 0)."""
    keep = (np.arange(N_HANDS) == side).astype(np.float64)
    scaled = {
        name: getattr(rt, name) * keep
        for name in RowTargets._fields
        if name.startswith("w_") and name not in ("w_bilateral_x", "w_bilateral_y")
    }
    zero = np.zeros_like(rt.w_bilateral_x)
    return rt._replace(**scaled, w_bilateral_x=zero, w_bilateral_y=zero)


def _lm_stage(
    objective: BatchObjective,
    q: FloatArray,
    rt: RowTargets,
    terms: tuple[str, ...],
    stage_free: np.ndarray,
    max_iterations: int,
    tolerance: float,
) -> tuple[FloatArray, np.ndarray]:
    """Projected LM of ``PinocchioSolver.run_stage`` on rows q (N, A); (q, converged).

    Every row follows the per-frame solver's sequence exactly: a trial step with damping μ;
    a rejected trial leaves the row where it is with 10 μ (its cost, gradient and Gauss-
    Newton matrix unchanged), an accepted one moves it with μ / 10 and counts as an
    iteration; the row stops on a small decrease or step, on a rejection at the largest
    damping (a local minimum), when no joint is free to move, or after ``max_iterations``
    accepted steps (not converged). The per-frame solver retries a rejected step inside its
    iteration; here the retry is the row's next pass, so retries of a few rows share one
    kinematics evaluation with every other row's next step instead of costing one each.

    The normal equations are formed, row by row in a compiled kernel
    (:meth:`BatchObjective.normal_equations`), only over the joints some row of the stage
    may move (``c`` of the A columns); every other column of J is zero for every row.
    """
    robot = objective.robot
    N = q.shape[0]
    q = q.copy()
    converged = np.ones(N, dtype=bool)
    cols = np.flatnonzero(stage_free.any(axis=0))
    live = np.flatnonzero(stage_free.any(axis=1))
    if live.size == 0:
        return q, converged
    lo, hi = robot.arm_lower[cols], robot.arm_upper[cols]
    free_c = stage_free[:, cols]
    freef = free_c.astype(np.float64)
    eye = np.eye(cols.size)

    def evaluate(q_full: FloatArray, rows: np.ndarray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Cost, gradient and Gauss-Newton matrix (regularised) of rows ``rows``."""
        return objective.normal_equations(q_full, rt, rows, terms, cols, freef[rows])

    cost, g, H = evaluate(q[live], live)
    mu = np.full(live.size, DAMPING_INITIAL)
    steps = np.zeros(live.size, dtype=np.int64)  # accepted steps per row
    # Each pass either moves a row or raises its damping (at most log10(max/min) times
    # in a row), so this bounds the passes without ever binding before max_iterations.
    for _ in range(max_iterations * (2 + int(np.log10(DAMPING_MAX / DAMPING_MIN)))):
        q_live = q[live]
        qc = q_live[:, cols]
        at_lower = (qc <= lo + AT_LIMIT_RAD) & (g > 0)
        at_upper = (qc >= hi - AT_LIMIT_RAD) & (g < 0)
        free = free_c[live] & ~at_lower & ~at_upper
        stuck = ~free.any(axis=1)  # no joint may move: done, converged
        fixed = ~free
        # A joint that may not move gets an identity row and column: its step is exactly 0
        # and the free block is the system the per-frame solver solves.
        system = np.where(fixed[:, :, None] | fixed[:, None, :], 0.0, H) + fixed[:, :, None] * eye
        trial = np.flatnonzero(~stuck)
        accept = np.zeros(live.size, dtype=bool)
        at_max = np.zeros(live.size, dtype=bool)
        small = np.zeros(live.size, dtype=bool)
        if trial.size:
            g_free = np.where(free[trial], g[trial], 0.0)
            step = -_solve(system[trial] + mu[trial, None, None] * eye, g_free)
            q_try = q_live[trial]
            q_try[:, cols] = np.clip(qc[trial] + step, lo, hi)
            c_try, g_try, H_try = evaluate(q_try, live[trial])
            ok = c_try < cost[trial]
            accept[trial] = ok
            at_max[trial] = ~ok & (mu[trial] >= DAMPING_MAX)
            took = trial[ok]
            small[took] = (cost[took] - c_try[ok] < tolerance) | (
                np.max(np.abs(q_try[ok] - q_live[took]), axis=1) < STEP_TOLERANCE_RAD
            )
            # Trials carry their gradients and matrices (as ``pinocchio`` carries its
            # Jacobians): an accepted row needs them next, so it costs one evaluation.
            q[live[took]] = q_try[ok]
            cost[took], g[took], H[took] = c_try[ok], g_try[ok], H_try[ok]
        rejected = ~stuck & ~accept & ~at_max
        mu = np.where(accept, np.maximum(mu / 10.0, DAMPING_MIN), mu)
        mu = np.where(rejected, np.minimum(mu * 10.0, DAMPING_MAX), mu)
        steps += accept
        budget = accept & ~small & (steps >= max_iterations)
        converged[live[budget]] = False
        keep = np.flatnonzero(~(stuck | at_max | small | budget))
        live, mu, steps = live[keep], mu[keep], steps[keep]
        cost, g, H = cost[keep], g[keep], H[keep]
        if live.size == 0:
            break
    converged[live] = False
    return q, converged


def _solve(system: FloatArray, rhs: FloatArray) -> FloatArray:
    """Batched solve of (n, A, A) x = (n, A), falling back row-wise on singular systems."""
    try:
        return np.asarray(np.linalg.solve(system, rhs[..., None])[..., 0], dtype=np.float64)
    except np.linalg.LinAlgError:
        out = np.zeros_like(rhs)
        for i in range(rhs.shape[0]):
            try:
                out[i] = np.linalg.solve(system[i], rhs[i])
            except np.linalg.LinAlgError:
                out[i] = np.linalg.lstsq(system[i], rhs[i], rcond=None)[0]
        return out
