"""``batched``: the four-stage projected Levenberg-Marquardt of ``pinocchio``, vectorised
over every frame × initialization candidate of a sequence at once.

Frames are independent and all start from the same candidates, so the per-frame solve
is a map over rows ``(frame, candidate)``. This solver runs that map as array operations:

- :class:`~retarget_framework.batch_kinematics.BatchKinematics` gives the arm frames and
  their analytic Jacobians for all rows in one pass (no per-row Pinocchio call);
- :class:`BatchObjective` is :class:`~retarget_framework.objective.FrameObjective` with a
  leading row axis: the same residual blocks, weights, singular-point rules and Jacobians.
  A term that does not apply to a row (inactive arm, absent target, straight arm) has
  weight 0, which leaves its residual and normal-equation contribution exactly zero, as
  omitting the block does per frame;
- :func:`_lm_stage` is :meth:`PinocchioSolver.run_stage
  <retarget_plugins.solvers.pinocchio_solver.PinocchioSolver.run_stage>` row-wise: the same
  damping schedule, active set at the limits, projection and stopping rules, with rows
  leaving the batch as they stop. Joints a row may not move get an identity row in the
  normal equations, so their step is exactly zero and the free block solves the same
  system as the per-frame solver;
- candidates, the palm start, the "per-arm best" combined start and the tie-break toward
  the reference follow :class:`~retarget_framework.ik.FrameIKSolver` exactly.

Results agree with ``pinocchio`` frame by frame up to floating-point summation order.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from retarget_framework.batch_kinematics import FRAME_ROLES, BatchKinematics, frame_index
from retarget_framework.geometry import EPS_LENGTH
from retarget_framework.ik import (
    COST_TIE,
    DISTAL_DISTINCT_RAD,
    LIMIT_SLACK_RAD,
    STAGE_NAMES,
    TIE_BREAK_PER_RAD2,
    ChunkedIKSolver,
    SolverConfig,
    StartLibrary,
    branch_starts,
    nearest_entries,
    stage_tolerance,
)
from retarget_framework.objective import (
    ALL_TERMS,
    ARM_TERMS,
    MIN_SIN_FLEXION,
    FrameObjective,
    ObjectiveWeights,
)
from retarget_framework.robot import RobotKinematics
from retarget_framework.types import LEFT, N_HANDS, RIGHT, FloatArray, GeometricTargets, IKResult
from retarget_plugins.solvers.pinocchio_solver import (
    DAMPING_INITIAL,
    DAMPING_MAX,
    DAMPING_MIN,
    STEP_TOLERANCE_RAD,
)

AT_LIMIT_RAD = 1e-12  # a joint this close to a bound is "at" it (as in ``pinocchio``) [rad]
CHUNK_FRAMES = 256  # frames solved together: bounds memory, keeps arrays in cache
SMALL_ANGLE_RAD = 1e-6  # below this, log3/Jlog3 use their Taylor series [rad]
NEAR_PI_RAD = 1e-6  # within this of π, log3 reads the axis from the symmetric part [rad]
ARM_ROLE_TERMS = set(ARM_TERMS)  # terms that differentiate the shoulder, elbow and wrist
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


def _finite_targets(targets: GeometricTargets, start: int, stop: int) -> np.ndarray:
    """(stop - start,) frames whose active arms' targets are all finite. RowTargets zeroes
    NaN (absent terms), so a frame with NaN targets is caught here, as the per-frame
    solver's NaN cost catches it: both hold such a frame at the reference, flagged."""
    active = np.asarray(targets.active[start:stop], dtype=bool)  # (T, H)
    ok = np.ones(stop - start, dtype=bool)
    for name in (
        "palm_rotation_robot",
        "upper_arm_dir_robot",
        "forearm_dir_robot",
        "elbow_flexion_rad",
        "elbow_bend_dir_robot",
        "elbow_position_robot",
        "wrist_position_robot",
    ):
        values = getattr(targets, name)
        if values is None:
            continue
        v = np.asarray(values[start:stop], dtype=np.float64)
        finite = np.isfinite(v.reshape(*v.shape[:2], -1)).all(axis=-1)  # (T, H)
        ok &= np.all(finite | ~active, axis=1)
    return ok


# -- SO(3) helpers, batched ------------------------------------------------------------------
def _hat(v: FloatArray) -> FloatArray:
    """Skew matrices (..., 3, 3) of vectors (..., 3)."""
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def log3(R: FloatArray) -> FloatArray:
    """Rotation vectors (N, 3) of rotations (N, 3, 3), like ``pinocchio.log3``."""
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    vee = np.stack(
        [R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=-1
    )
    sin = np.sin(theta)
    small = theta < SMALL_ANGLE_RAD
    factor = np.where(small, 0.5 + theta**2 / 12.0, theta / (2.0 * np.where(small, 1.0, sin)))
    out = factor[:, None] * vee
    near_pi = theta > np.pi - NEAR_PI_RAD
    if np.any(near_pi):
        # sin θ ≈ 0 there: the axis comes from R + Rᵀ = 2 cos θ I + 2 (1 - cos θ) a aᵀ.
        Rn, th = R[near_pi], theta[near_pi]
        diag = np.diagonal(Rn, axis1=-2, axis2=-1)
        a2 = np.clip((diag - cos[near_pi, None]) / (1.0 - cos[near_pi, None]), 0.0, None)
        axis = np.sqrt(a2)
        k = np.argmax(a2, axis=-1)
        sym = 0.5 * (Rn + np.swapaxes(Rn, -1, -2))
        ref = sym[np.arange(k.size), k]  # row k ∝ a_k a: fixes the relative signs
        axis = np.copysign(axis, ref * np.sign(ref[np.arange(k.size), k])[:, None])
        sign = np.sign(np.sum(axis * vee[near_pi], axis=-1))
        axis *= np.where(sign == 0.0, 1.0, sign)[:, None]
        out[near_pi] = th[:, None] * axis
    return out


def jlog3(w: FloatArray) -> FloatArray:
    """Jacobians (N, 3, 3) of log3 w.r.t. a local perturbation, at rotation vectors (N, 3)
    (``pinocchio.Jlog3``): I + ½[w]× + (1/θ² − (1 + cos θ)/(2 θ sin θ)) [w]×²."""
    theta = np.linalg.norm(w, axis=-1)
    small = theta < SMALL_ANGLE_RAD
    th = np.where(small, 1.0, theta)
    alpha = np.where(small, 1.0 / 12.0, 1.0 / th**2 - (1.0 + np.cos(th)) / (2.0 * th * np.sin(th)))
    K = _hat(w)
    return np.eye(3) + 0.5 * K + alpha[:, None, None] * (K @ K)


def _unit_jacobian(v: FloatArray, Jv: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Batched unit vectors (N, 3), their Jacobians (N, 3, A) and the norms (N,)."""
    norm = np.linalg.norm(v, axis=-1)
    ok = norm >= EPS_LENGTH
    safe = np.where(ok, norm, 1.0)
    n = np.where(ok[:, None], v / safe[:, None], 0.0)
    Jn = (Jv - n[:, :, None] * np.einsum("ni,nia->na", n, Jv)[:, None, :]) / safe[:, None, None]
    return n, np.where(ok[:, None, None], Jn, 0.0), norm


# -- targets and objective ---------------------------------------------------------------
class RowTargets(NamedTuple):
    """Targets per row, every term present: absent or inapplicable terms have weight 0.

    Weights are the objective's λ already multiplied by the per-frame weights (bend
    observability, palm confidence, bilateral weight) and the arm-active masks.
    """

    upper_arm: FloatArray  # (N, H, 3)
    forearm: FloatArray
    bend_dir: FloatArray
    flexion: FloatArray  # (N, H)
    wrist_position: FloatArray  # (N, H, 3)
    elbow_position: FloatArray
    palm_rotation: FloatArray  # (N, H, 3, 3)
    relation: FloatArray  # (N, 2)
    w_upper_arm: FloatArray  # (N, H)
    w_forearm: FloatArray
    w_bend: FloatArray
    w_flexion: FloatArray
    w_position_wrist: FloatArray
    w_position_elbow: FloatArray
    w_palm: FloatArray
    w_bilateral_x: FloatArray  # (N,)
    w_bilateral_y: FloatArray
    active: np.ndarray  # (N, H) bool

    def take(self, rows: np.ndarray) -> RowTargets:
        return RowTargets(*(a[rows] for a in self))

    @classmethod
    def from_targets(cls, targets: GeometricTargets, weights: ObjectiveWeights) -> RowTargets:
        """One row per frame of ``targets``."""
        T = targets.frames
        active = np.asarray(targets.active, dtype=bool)
        on = active.astype(np.float64)

        def term(values: FloatArray | None, shape: tuple[int, ...]) -> tuple[FloatArray, bool]:
            if values is None:
                return np.zeros(shape), False
            return np.nan_to_num(np.asarray(values, dtype=np.float64)), True

        def weight(present: bool, lam: float, per_frame: FloatArray | None = None) -> FloatArray:
            if not present or lam <= 0.0:
                return np.zeros((T, N_HANDS))
            w = lam * on
            return w if per_frame is None else np.maximum(w * per_frame, 0.0)

        upper, has_u = term(targets.upper_arm_dir_robot, (T, N_HANDS, 3))
        fore, has_f = term(targets.forearm_dir_robot, (T, N_HANDS, 3))
        bend, has_b = term(targets.elbow_bend_dir_robot, (T, N_HANDS, 3))
        has_b = has_b and targets.elbow_bend_weight is not None
        bend_w = (
            np.zeros((T, N_HANDS))
            if targets.elbow_bend_weight is None
            else np.asarray(targets.elbow_bend_weight, dtype=np.float64)
        )
        flex, has_t = term(targets.elbow_flexion_rad, (T, N_HANDS))
        wrist, has_w = term(targets.wrist_position_robot, (T, N_HANDS, 3))
        elbow, has_e = term(targets.elbow_position_robot, (T, N_HANDS, 3))
        relation, has_r = term(targets.wrist_relation, (T, 2))
        palm_w = (
            np.ones((T, N_HANDS))
            if targets.palm_weight is None
            else np.asarray(targets.palm_weight, dtype=np.float64)
        )
        bil = (
            np.zeros(T)
            if targets.bilateral_weight is None
            else np.asarray(targets.bilateral_weight, dtype=np.float64)
        )
        bil = np.where(has_r & (bil > 0.0) & active.all(axis=1), bil, 0.0)
        return cls(
            upper_arm=upper,
            forearm=fore,
            bend_dir=bend,
            flexion=flex,
            wrist_position=wrist,
            elbow_position=elbow,
            palm_rotation=np.asarray(targets.palm_rotation_robot, dtype=np.float64),
            relation=relation,
            w_upper_arm=weight(has_u, weights.upper_arm),
            w_forearm=weight(has_f, weights.forearm),
            w_bend=weight(has_b, weights.bend, bend_w),
            w_flexion=weight(has_t, weights.flexion),
            w_position_wrist=weight(has_w, weights.position),
            w_position_elbow=weight(has_e, weights.position),
            w_palm=weight(True, weights.palm, palm_w),
            w_bilateral_x=np.maximum(weights.bilateral_x * bil, 0.0),
            w_bilateral_y=np.maximum(weights.bilateral_y * bil, 0.0),
            active=active,
        )


class BatchObjective:
    """:class:`~retarget_framework.objective.FrameObjective` over a row axis ``N``.

    :meth:`evaluate` returns the residual blocks without the regularization; the
    regularization's contribution (diagonal, known in closed form) is added by the solver.
    """

    def __init__(self, robot: RobotKinematics, weights: ObjectiveWeights) -> None:
        self.q_anchor = robot.reference_commands[: robot.arm_dof].copy()  # as FrameObjective
        self.robot = robot
        self.weights = weights
        self.kinematics = BatchKinematics(robot)
        self.shoulder_width = robot.shoulder_width

    def evaluate(
        self,
        q_arms: FloatArray,
        rt: RowTargets,
        terms: tuple[str, ...],
        jacobians: bool = True,
    ) -> tuple[FloatArray, FloatArray | None]:
        """Residuals r (N, m) and, if asked, Jacobians (N, m, A); rows of weight 0 are 0."""
        r, J, _ = self.evaluate_blocks(q_arms, rt, terms, jacobians)
        return r, J

    def evaluate_blocks(
        self,
        q_arms: FloatArray,
        rt: RowTargets,
        terms: tuple[str, ...],
        jacobians: bool = True,
        blocks: frozenset[str] | None = None,
    ) -> tuple[FloatArray, FloatArray | None, frozenset[str]]:
        """:meth:`evaluate` with control of the residual layout.

        A block (a term, both arms) that no row weighs is left out: its rows would be
        exactly zero in every row's residual and normal equations (the absolute-position
        terms of the relative-geometry method, the bilateral rows of one-arm frames).
        ``blocks`` fixes which blocks are stacked instead, so that evaluations of
        different row subsets share one layout (an LM stage carries trial Jacobians);
        the blocks used are returned.
        """
        roles = tuple(
            role
            for role, used in (
                ("shoulder", bool(ARM_ROLE_TERMS & set(terms))),
                ("elbow", bool(ARM_ROLE_TERMS & set(terms))),
                ("wrist", bool((ARM_ROLE_TERMS | {"bilateral"}) & set(terms))),
                ("palm", "palm" in terms),
            )
            if used
        )
        poses = self.kinematics.poses(q_arms, jacobians, roles)
        N, A = q_arms.shape
        H = N_HANDS
        # Both arms at once: frame k = role · H + side, so the frame axis splits into
        # (role, side); per-arm quantities are flattened to NH = N · H rows.
        pos = poses.position.reshape(N, len(FRAME_ROLES), H, 3)
        rot = poses.rotation.reshape(N, len(FRAME_ROLES), H, 3, 3)
        jac = (
            None if poses.jacobian is None else poses.jacobian.reshape(N, len(FRAME_ROLES), H, 6, A)
        )
        NH = N * H
        r_blocks: list[FloatArray] = []
        J_blocks: list[FloatArray] = []
        used: list[str] = []
        zero = np.zeros((NH, 3, A))

        def include(key: str, weight: FloatArray) -> bool:
            if not (np.any(weight > 0.0) if blocks is None else key in blocks):
                return False
            used.append(key)
            return True

        def add(key: str, r: FloatArray, J: FloatArray | None, weight: FloatArray) -> None:
            """Per-arm block: r (NH, k), J (NH, k, A), weight (N, H)."""
            if not include(key, weight):
                return
            s = np.sqrt(weight).reshape(NH)
            # Residuals and Jacobians are finite (targets NaN-free, unit vectors guarded),
            # so s = 0 leaves a row exactly 0 without a select.
            k = r.shape[1]
            r_blocks.append((s[:, None] * r).reshape(N, H * k))
            if jacobians:
                assert J is not None
                J_blocks.append((s[:, None, None] * J).reshape(N, H * k, A))

        def add_pair(key: str, r: FloatArray, J: FloatArray | None, weight: FloatArray) -> None:
            """Bilateral block: r (N, 1), J (N, 1, A), weight (N,)."""
            if not include(key, weight):
                return
            s = np.sqrt(weight)
            r_blocks.append(s[:, None] * r)
            if jacobians:
                assert J is not None
                J_blocks.append(s[:, None, None] * J)

        def role(k: int) -> tuple[FloatArray, FloatArray]:
            role_J = zero if jac is None else jac[:, k, :, :3].reshape(NH, 3, A)
            return pos[:, k].reshape(NH, 3), role_J

        def flat(a: FloatArray) -> FloatArray:
            return a.reshape(NH, *a.shape[2:])

        (pS, JS), (pE, JE), (pW, JW) = role(0), role(1), role(2)
        u, Ju, _ = _unit_jacobian(pE - pS, JE - JS)
        f, Jf, _ = _unit_jacobian(pW - pE, JW - JE)
        if "upper_arm" in terms:
            add("upper_arm", u - flat(rt.upper_arm), Ju, rt.w_upper_arm)
        if "forearm" in terms:
            add("forearm", f - flat(rt.forearm), Jf, rt.w_forearm)
        c = np.clip(np.sum(u * f, axis=-1), -1.0, 1.0)
        dc = np.einsum("ni,nia->na", f, Ju) + np.einsum("ni,nia->na", u, Jf)  # (NH, A)
        if "flexion" in terms:
            sin_t = np.sqrt(np.maximum(0.0, 1.0 - c * c))
            ok = (sin_t > MIN_SIN_FLEXION).reshape(N, H)
            Jtheta = -dc / np.where(ok.reshape(NH), sin_t, 1.0)[:, None]
            theta = np.arccos(c) - flat(rt.flexion)
            add("flexion", theta[:, None], Jtheta[:, None, :], np.where(ok, rt.w_flexion, 0.0))
        if "bend" in terms:
            g = f - c[:, None] * u
            Jg = Jf - u[:, :, None] * dc[:, None, :] - c[:, None, None] * Ju
            b, Jb, g_norm = _unit_jacobian(g, Jg)
            ok = (g_norm > MIN_SIN_FLEXION).reshape(N, H)
            add("bend", b - flat(rt.bend_dir), Jb, np.where(ok, rt.w_bend, 0.0))
        if "position" in terms:
            add("wrist", pW - flat(rt.wrist_position), JW, rt.w_position_wrist)
            add("elbow", pE - flat(rt.elbow_position), JE, rt.w_position_elbow)
        if "palm" in terms:
            R = rot[:, 3].reshape(NH, 3, 3)
            rel = np.swapaxes(flat(rt.palm_rotation), -1, -2) @ R
            e = log3(rel)
            Je = None
            if jac is not None:
                Je = jlog3(e) @ (np.swapaxes(R, -1, -2) @ jac[:, 3, :, 3:].reshape(NH, 3, A))
            add("palm", e, Je, rt.w_palm)
        if "bilateral" in terms:
            pL, pR = pos[:, 2, LEFT], pos[:, 2, RIGHT]
            d = self.shoulder_width
            dy, dz = pR[:, 1] - pL[:, 1], pR[:, 2] - pL[:, 2]
            sign = np.where(dy >= 0.0, 1.0, -1.0)
            Jx = Jz = None
            if jac is not None:
                JL, JR = jac[:, 2, LEFT, :3], jac[:, 2, RIGHT, :3]
                Jx = (sign[:, None] * (JR[:, 1] - JL[:, 1]) / d)[:, None, :]
                Jz = ((JR[:, 2] - JL[:, 2]) / d)[:, None, :]
            bx = (np.abs(dy) / d - rt.relation[:, 0])[:, None]
            add_pair("bilateral_x", bx, Jx, rt.w_bilateral_x)
            add_pair("bilateral_y", (dz / d - rt.relation[:, 1])[:, None], Jz, rt.w_bilateral_y)
        r = np.concatenate(r_blocks, axis=1) if r_blocks else np.zeros((N, 0))
        if not jacobians:
            return r, None, frozenset(used)
        J = np.concatenate(J_blocks, axis=1) if J_blocks else np.zeros((N, 0, A))
        return r, J, frozenset(used)

    def cost(
        self, q_arms: FloatArray, rt: RowTargets, terms: tuple[str, ...] = ALL_TERMS
    ) -> FloatArray:
        """(N,) full-objective values without regularization, as ``FrameObjective.cost``."""
        r, _ = self.evaluate(q_arms, rt, terms, jacobians=False)
        return np.einsum("nm,nm->n", r, r)


# -- the solver --------------------------------------------------------------------------
class BatchedSolver(ChunkedIKSolver):
    """Every frame × candidate of a sequence solved together (see the module docstring).

    Attributes:
        config: the :class:`BatchedSolverConfig`.
    """

    # A split repeats the per-iteration overhead in each process, yet halves pay already at
    # demo lengths: the 16 demo sequences (~97 frames) took 1.57 s in two processes vs
    # 2.01 s in one (2 cores).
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
            stage_residuals=np.concatenate([p.stage_residuals for p in parts]),  # type: ignore[misc]
            fallback=np.concatenate([p.fallback for p in parts]),  # type: ignore[misc]
        )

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

        def within_limits(q: FloatArray) -> np.ndarray:
            return (
                np.all(np.isfinite(q), axis=-1)
                & np.all(q >= lo - LIMIT_SLACK_RAD, axis=-1)
                & np.all(q <= hi + LIMIT_SLACK_RAD, axis=-1)
            )

        # Stage 1 from every candidate, then the arm branches worth refining
        # (FrameIKSolver.solve_frame and ik.branch_starts).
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
            within_limits(q1).reshape(T, C),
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
        valid_all[frame_of, slot] = within_limits(q_b)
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
        fallback = (best < 0) | ~np.isfinite(best_cost) | ~_finite_targets(targets, start, stop)
        idx = np.arange(T)
        pick = np.maximum(best, 0)
        q_out = np.where(fallback[:, None], q_ref, np.clip(q_all[idx, pick], lo, hi))
        return IKResult(
            q_arms=q_out,
            residual=np.where(fallback, np.nan, cost_all[idx, pick]),
            converged=conv_all[idx, pick] & ~fallback,
            stage_residuals=np.where(fallback[:, None], np.nan, per_all[idx, pick]),
            fallback=fallback,
        )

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
                found = distinct.any(axis=1)
                entry = order[np.arange(rows.size), np.argmax(distinct, axis=1)]
                entry = np.where(found, entry, picks[side][0])  # no alternative: reuse
                picks[side].append(entry)
                sub = alternative[rows]
                sub[found[:, None] & cols[None]] = library.q[entry[found]][:, cols].reshape(-1)
                alternative[rows] = sub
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

    Every row follows the per-frame solver's sequence exactly: a trial step with damping
    μ; a rejected trial leaves the row where it is with 10 μ (its residual and Jacobian
    unchanged), an accepted one moves it with μ / 10 and counts as an iteration; the row
    stops on a small decrease or step, on a rejection at the largest damping (a local
    minimum), when no joint is free to move, or after ``max_iterations`` accepted steps
    (not converged). The per-frame solver retries a rejected step inside its iteration;
    here the retry is the row's next pass, so retries of a few rows share one kinematics
    evaluation with every other row's next step instead of costing one each.

    The normal equations are formed only over the joints some row of the stage may move
    (``c`` of the A columns); every other column of J is zero for every row.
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
    anchor = np.broadcast_to(objective.q_anchor[cols], (N, cols.size))  # (N, c): the reference
    free_c = stage_free[:, cols]
    freef = free_c.astype(np.float64)
    w_reg = max(objective.weights.regularization, 0.0)
    eye = np.eye(cols.size)
    blocks: frozenset[str] | None = None  # the stage's residual layout, fixed by its start

    def evaluate(
        q_full: FloatArray, sub: RowTargets, rows: np.ndarray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        nonlocal blocks
        r, J, blocks = objective.evaluate_blocks(q_full, sub, terms, True, blocks)
        assert J is not None
        reg = (q_full[:, cols] - anchor[rows]) * freef[rows]
        cost = np.einsum("nm,nm->n", r, r) + w_reg * np.einsum("na,na->n", reg, reg)
        return r, J[:, :, cols] * freef[rows, None, :], cost, reg

    sub = rt.take(live)
    r, J, cost, reg = evaluate(q[live], sub, live)
    mu = np.full(live.size, DAMPING_INITIAL)
    steps = np.zeros(live.size, dtype=np.int64)  # accepted steps per row
    # Each pass either moves a row or raises its damping (at most log10(max/min) times
    # in a row), so this bounds the passes without ever binding before max_iterations.
    for _ in range(max_iterations * (2 + int(np.log10(DAMPING_MAX / DAMPING_MIN)))):
        q_live = q[live]
        qc, fl = q_live[:, cols], freef[live]
        Jt = np.swapaxes(J, 1, 2)  # (n, c, m)
        g = (Jt @ r[:, :, None])[:, :, 0] + w_reg * reg * fl
        at_lower = (qc <= lo + AT_LIMIT_RAD) & (g > 0)
        at_upper = (qc >= hi - AT_LIMIT_RAD) & (g < 0)
        free = free_c[live] & ~at_lower & ~at_upper
        stuck = ~free.any(axis=1)  # no joint may move: done, converged
        H = Jt @ J + w_reg * (fl[:, :, None] * eye)
        fixed = ~free
        # A joint that may not move gets an identity row and column: its step is exactly 0
        # and the free block is the system the per-frame solver solves.
        H = np.where(fixed[:, :, None] | fixed[:, None, :], 0.0, H) + fixed[:, :, None] * eye
        trial = np.flatnonzero(~stuck)
        accept = np.zeros(live.size, dtype=bool)
        at_max = np.zeros(live.size, dtype=bool)
        small = np.zeros(live.size, dtype=bool)
        if trial.size:
            g_free = np.where(free[trial], g[trial], 0.0)
            step = -_solve(H[trial] + mu[trial, None, None] * eye, g_free)
            q_try = q_live[trial]
            q_try[:, cols] = np.clip(qc[trial] + step, lo, hi)
            r_try, J_try, c_try, reg_try = evaluate(q_try, sub.take(trial), live[trial])
            ok = c_try < cost[trial]
            accept[trial] = ok
            at_max[trial] = ~ok & (mu[trial] >= DAMPING_MAX)
            took = trial[ok]
            small[took] = (cost[took] - c_try[ok] < tolerance) | (
                np.max(np.abs(q_try[ok] - q_live[took]), axis=1) < STEP_TOLERANCE_RAD
            )
            # Trials carry their residuals and Jacobians (as in ``pinocchio``): an
            # accepted row needs J there next, so it costs one kinematics pass, not two.
            q[live[took]] = q_try[ok]
            r[took], J[took], cost[took], reg[took] = r_try[ok], J_try[ok], c_try[ok], reg_try[ok]
        rejected = ~stuck & ~accept & ~at_max
        mu = np.where(accept, np.maximum(mu / 10.0, DAMPING_MIN), mu)
        mu = np.where(rejected, np.minimum(mu * 10.0, DAMPING_MAX), mu)
        steps += accept
        budget = accept & ~small & (steps >= max_iterations)
        converged[live[budget]] = False
        keep = np.flatnonzero(~(stuck | at_max | small | budget))
        live, mu, steps, sub = live[keep], mu[keep], steps[keep], sub.take(keep)
        r, J, cost, reg = r[keep], J[keep], cost[keep], reg[keep]
        if live.size == 0:
            break
    converged[live] = False
    return q, converged


def _solve(system: FloatArray, rhs: FloatArray) -> FloatArray:
    """Batched solve of (n, A, A) x = (n, A), falling back row-wise on singular systems."""
    try:
        return np.linalg.solve(system, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:
        out = np.zeros_like(rhs)
        for i in range(rhs.shape[0]):
            try:
                out[i] = np.linalg.solve(system[i], rhs[i])
            except np.linalg.LinAlgError:
                out[i] = np.linalg.lstsq(system[i], rhs[i], rcond=None)[0]
        return out
