"""``batched``: the four-stage projected Levenberg-Marquardt of ``pinocchio``, vectorised
over every frame × initialization candidate of a sequence at once.

Frames are independent and all start from the same candidates, so the per-frame solve
is a map over rows ``(frame, candidate)``. This solver runs that map as array operations:

- :class:`BatchObjective` is :class:`~retarget_framework.objective.FrameObjective` with a
  leading row axis: the same residual blocks, weights, singular-point rules and Jacobians,
  evaluated by one compiled kernel over the rows. Per row it runs the arm chains' forward
  kinematics and analytic Jacobians (:func:`~retarget_framework.batch_kinematics.chain_row`,
  no Pinocchio call), the residuals (the per-frame objective's own compiled arm rows, the
  palm's log map, the bilateral relation) and the LM's normal equations. A term that does
  not apply to a row (inactive arm, absent target, straight arm) has weight 0 and writes
  no residual, as omitting the block does per frame;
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

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from retarget_framework.batch_kinematics import (
    FRAME_ROLES,
    BatchKinematics,
    Chain,
    chain_row,
    chain_work,
    frame_index,
)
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
from retarget_framework.jit import jit, jit_inline
from retarget_framework.objective import (
    ALL_TERMS,
    ARM_ROW_TARGETS,
    ARM_ROWS_MAX,
    ARM_TERMS,
    FrameObjective,
    ObjectiveWeights,
    arm_rows,
    arm_rows_work,
    put_rows,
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
# Role indices of the frame axis (frame = role · H + side), constants of the kernels.
SHOULDER_FRAME, ELBOW_FRAME = FRAME_ROLES.index("shoulder"), FRAME_ROLES.index("elbow")
WRIST_FRAME, PALM_FRAME = FRAME_ROLES.index("wrist"), FRAME_ROLES.index("palm")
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


# -- SO(3) helpers, compiled --------------------------------------------------------------
@jit_inline
def _log3_row(R: FloatArray, out: FloatArray) -> None:
    """Rotation vector (3,) of a rotation (3, 3), like ``pinocchio.log3``."""
    cos = min(1.0, max(-1.0, (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0))
    theta = math.acos(cos)
    v0, v1, v2 = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    if theta < SMALL_ANGLE_RAD:
        factor = 0.5 + theta * theta / 12.0
    else:
        factor = theta / (2.0 * math.sin(theta))
    out[0], out[1], out[2] = factor * v0, factor * v1, factor * v2
    if theta <= math.pi - NEAR_PI_RAD:
        return
    # sin θ ≈ 0 here: the axis comes from R + Rᵀ = 2 cos θ I + 2 (1 - cos θ) a aᵀ.
    a2 = np.empty(3)
    for i in range(3):
        a2[i] = max((R[i, i] - cos) / (1.0 - cos), 0.0)
    k = int(np.argmax(a2))
    ref_k = R[k, k]  # row k of the symmetric part ∝ a_k a: fixes the relative signs
    sign_k = 1.0 if ref_k > 0.0 else (-1.0 if ref_k < 0.0 else 0.0)
    axis = np.empty(3)
    for j in range(3):
        axis[j] = math.copysign(math.sqrt(a2[j]), 0.5 * (R[k, j] + R[j, k]) * sign_k)
    dot = axis[0] * v0 + axis[1] * v1 + axis[2] * v2
    sign = -1.0 if dot < 0.0 else 1.0
    for j in range(3):
        out[j] = theta * axis[j] * sign


@jit_inline
def _jlog3_row(w: FloatArray, out: FloatArray) -> None:
    """Jacobian (3, 3) of log3 w.r.t. a local perturbation at rotation vector w (3,)
    (``pinocchio.Jlog3``): I + ½[w]× + (1/θ² − (1 + cos θ)/(2 θ sin θ)) [w]×²."""
    theta = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if theta < SMALL_ANGLE_RAD:
        alpha = 1.0 / 12.0
    else:
        alpha = 1.0 / theta**2 - (1.0 + math.cos(theta)) / (2.0 * theta * math.sin(theta))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    for i in range(3):
        for j in range(3):
            KK = K[i, 0] * K[0, j] + K[i, 1] * K[1, j] + K[i, 2] * K[2, j]
            out[i, j] = (1.0 if i == j else 0.0) + 0.5 * K[i, j] + alpha * KK


@jit
def _log3_rows(R: FloatArray, out: FloatArray) -> None:
    for n in range(R.shape[0]):
        _log3_row(R[n], out[n])


@jit
def _jlog3_rows(w: FloatArray, out: FloatArray) -> None:
    for n in range(w.shape[0]):
        _jlog3_row(w[n], out[n])


def log3(R: FloatArray) -> FloatArray:
    """Rotation vectors (N, 3) of rotations (N, 3, 3), like ``pinocchio.log3``."""
    R = np.ascontiguousarray(R, dtype=np.float64)
    out = np.empty((R.shape[0], 3))
    _log3_rows(R, out)
    return out


def jlog3(w: FloatArray) -> FloatArray:
    """Jacobians (N, 3, 3) of log3 w.r.t. a local perturbation, at rotation vectors (N, 3)
    (``pinocchio.Jlog3``)."""
    w = np.ascontiguousarray(w, dtype=np.float64)
    out = np.empty((w.shape[0], 3, 3))
    _jlog3_rows(w, out)
    return out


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


# Residual blocks of one frame, in the order of the term switches ``on`` (TERM_BLOCKS,):
# per side the arm terms (objective.arm_rows) and the palm, then the two bilateral rows.
TERM_BLOCKS = ("upper_arm", "forearm", "flexion", "bend", "wrist", "elbow", "palm",
               "bilateral_x", "bilateral_y")  # fmt: skip
ROW_RESIDUALS_MAX = N_HANDS * (ARM_ROWS_MAX + 3) + 2  # residual rows one frame can have


def term_switches(terms: tuple[str, ...]) -> FloatArray:
    """(TERM_BLOCKS,) 1.0 for the blocks of objective ``terms``, 0.0 for the others."""
    on = {"position": ("wrist", "elbow"), "bilateral": ("bilateral_x", "bilateral_y")}
    blocks = {block for term in terms for block in on.get(term, (term,))}
    return np.array([1.0 if block in blocks else 0.0 for block in TERM_BLOCKS])


@jit_inline
def _frame_residuals(
    chain: Chain, q: FloatArray, rt: RowTargets, i: int, on: FloatArray, want: np.ndarray,
    jacobians: bool, shoulder_width: float, kin: tuple, arm: tuple,
    r: FloatArray, J: FloatArray, row_side: np.ndarray,
) -> int:  # fmt: skip
    """Residuals of row ``i`` of ``rt`` at q (A,) into r (ROW_RESIDUALS_MAX,) and, if
    ``jacobians``, J (ROW_RESIDUALS_MAX, A); returns the rows written. The terms are those
    of :meth:`FrameObjective.evaluate` (its compiled arm rows, the palm's log map, the
    bilateral relation), weighted by ``rt``'s per-row weights times ``on``; a term of
    weight 0 writes no row, as a block the per-frame objective omits. ``row_side`` gets
    each row's arm (-1: both). ``kin`` and ``arm`` are the scratch of :func:`_scratch`."""
    chain_scratch, position, rotation, jac = kin
    target, weight, work, palm_e, palm_J, Jl, rel, value, Jv = arm
    chain_row(chain, q, want, jacobians, chain_scratch, position, rotation, jac)
    A = q.size
    m = 0
    for h in range(N_HANDS):
        first = m
        fS, fE = SHOULDER_FRAME * N_HANDS + h, ELBOW_FRAME * N_HANDS + h
        fW, fP = WRIST_FRAME * N_HANDS + h, PALM_FRAME * N_HANDS + h
        for k in range(3):
            target[k] = rt.upper_arm[i, h, k]
            target[3 + k] = rt.forearm[i, h, k]
            target[7 + k] = rt.bend_dir[i, h, k]
            target[10 + k] = rt.wrist_position[i, h, k]
            target[13 + k] = rt.elbow_position[i, h, k]
        target[6] = rt.flexion[i, h]
        weight[0] = on[0] * rt.w_upper_arm[i, h]
        weight[1] = on[1] * rt.w_forearm[i, h]
        weight[2] = on[2] * rt.w_flexion[i, h]
        weight[3] = on[3] * rt.w_bend[i, h]
        weight[4] = on[4] * rt.w_position_wrist[i, h]
        weight[5] = on[5] * rt.w_position_elbow[i, h]
        m += arm_rows(
            position[fS], position[fE], position[fW],
            jac[fS, :3], jac[fE, :3], jac[fW, :3], jacobians,
            target, weight, work, r[m:], J[m:],
        )  # fmt: skip
        w_palm = on[6] * rt.w_palm[i, h]
        if w_palm > 0.0:
            R, P = rotation[fP], rt.palm_rotation[i, h]
            for a in range(3):  # rel = Pᵀ R
                for b in range(3):
                    rel[a, b] = P[0, a] * R[0, b] + P[1, a] * R[1, b] + P[2, a] * R[2, b]
            _log3_row(rel, palm_e)
            if jacobians:  # d log / dq = Jlog3 · Rᵀ · J_ω
                _jlog3_row(palm_e, Jl)
                for a in range(3):
                    for b in range(3):
                        rel[a, b] = Jl[a, 0] * R[b, 0] + Jl[a, 1] * R[b, 1] + Jl[a, 2] * R[b, 2]
                for a in range(3):
                    for j in range(A):
                        palm_J[a, j] = (
                            rel[a, 0] * jac[fP, 3, j] + rel[a, 1] * jac[fP, 4, j]
                            + rel[a, 2] * jac[fP, 5, j]
                        )  # fmt: skip
            m = put_rows(r, J, m, palm_e, palm_J, w_palm, jacobians)
        row_side[first:m] = h
    w_x, w_y = on[7] * rt.w_bilateral_x[i], on[8] * rt.w_bilateral_y[i]
    if w_x > 0.0 or w_y > 0.0:
        first = m
        fL, fR = WRIST_FRAME * N_HANDS + LEFT, WRIST_FRAME * N_HANDS + RIGHT
        d = shoulder_width
        dy = position[fR, 1] - position[fL, 1]
        dz = position[fR, 2] - position[fL, 2]
        sign = 1.0 if dy >= 0.0 else -1.0
        if jacobians:
            for j in range(A):
                Jv[0, j] = sign * (jac[fR, 1, j] - jac[fL, 1, j]) / d
        value[0] = abs(dy) / d - rt.relation[i, 0]
        m = put_rows(r, J, m, value, Jv, w_x, jacobians)
        if jacobians:
            for j in range(A):
                Jv[0, j] = (jac[fR, 2, j] - jac[fL, 2, j]) / d
        value[0] = dz / d - rt.relation[i, 1]
        m = put_rows(r, J, m, value, Jv, w_y, jacobians)
        row_side[first:m] = -1
    return m


@jit
def _scratch(chain: Chain, A: int) -> tuple[tuple, tuple]:
    """Work arrays of :func:`_frame_residuals`, allocated once per kernel call."""
    F = chain.frame_node.size
    kin = (chain_work(chain), np.empty((F, 3)), np.empty((F, 3, 3)), np.zeros((F, 6, A)))
    arm = (np.zeros(ARM_ROW_TARGETS), np.zeros(6), arm_rows_work(A), np.empty(3),
           np.empty((3, A)), np.empty((3, 3)), np.empty((3, 3)), np.empty(1),
           np.empty((1, A)))  # fmt: skip
    return kin, arm


@jit
def _residuals(
    chain: Chain, q: FloatArray, rt: RowTargets, rows: np.ndarray, on: FloatArray,
    want: np.ndarray, jacobians: bool, shoulder_width: float, r: FloatArray, J: FloatArray,
) -> None:  # fmt: skip
    """:func:`_frame_residuals` for rows q (N, A) of targets ``rt[rows]`` into r (N, M) and
    J (N, M, A), M = ROW_RESIDUALS_MAX, rows past a frame's residuals left zero."""
    A = q.shape[1]
    kin, arm = _scratch(chain, A)
    rn, Jn = np.empty(ROW_RESIDUALS_MAX), np.empty((ROW_RESIDUALS_MAX, A))
    row_side = np.empty(ROW_RESIDUALS_MAX, dtype=np.int64)
    for n in range(q.shape[0]):
        m = _frame_residuals(
            chain, q[n], rt, rows[n], on, want, jacobians, shoulder_width, kin, arm,
            rn, Jn, row_side,
        )  # fmt: skip
        r[n, :m] = rn[:m]
        if jacobians:
            J[n, :m] = Jn[:m]


@jit
def _normal_equations(
    chain: Chain, q: FloatArray, rt: RowTargets, rows: np.ndarray, on: FloatArray,
    want: np.ndarray, jacobians: bool, shoulder_width: float,
    cols: np.ndarray, free: FloatArray, anchor: FloatArray, w_reg: float,
    side_columns: np.ndarray, cost: FloatArray, g: FloatArray, H: FloatArray,
) -> None:  # fmt: skip
    """Per row of q (N, A): the cost rᵀr + w_reg |reg|² (N,) and, if ``jacobians``, the
    gradient Jᵀr + w_reg reg (N, c) and Gauss-Newton matrix JᵀJ + w_reg diag(free)
    (N, c, c) over the joints ``cols`` (c,), with J's columns masked by ``free`` (N, c)
    (0/1) and reg = (q[cols] - anchor) · free; ``side_columns`` (H, A) marks the joints
    that move each arm's frames. Forming them per row, without stacking J, is what the
    LM stage needs."""
    A, c = q.shape[1], cols.size
    kin, arm = _scratch(chain, A)
    r, J = np.empty(ROW_RESIDUALS_MAX), np.empty((ROW_RESIDUALS_MAX, A))
    row_side = np.empty(ROW_RESIDUALS_MAX, dtype=np.int64)
    reg, g_sum, H_sum = np.empty(c), np.empty(c), np.empty((c, c))
    # A residual row of one arm has nonzero Jacobian entries only in the joints that move
    # that arm's frames: its outer product is accumulated over those (ascending) alone.
    index = np.empty((N_HANDS + 1, c), dtype=np.int64)
    count = np.zeros(N_HANDS + 1, dtype=np.int64)
    for j in range(c):
        for h in range(N_HANDS):
            if side_columns[h, cols[j]]:
                index[h, count[h]] = j
                count[h] += 1
        index[N_HANDS, j] = j  # rows of both arms (bilateral): every joint
    count[N_HANDS] = c
    for n in range(q.shape[0]):
        m = _frame_residuals(
            chain, q[n], rt, rows[n], on, want, jacobians, shoulder_width, kin, arm,
            r, J, row_side,
        )  # fmt: skip
        total = 0.0
        for k in range(m):
            total += r[k] * r[k]
        for j in range(c):
            reg[j] = (q[n, cols[j]] - anchor[j]) * free[n, j]
            total += w_reg * reg[j] * reg[j]
        cost[n] = total
        if not jacobians:
            continue
        g_sum[:] = 0.0
        H_sum[:, :] = 0.0
        for k in range(m):
            side = row_side[k] if row_side[k] >= 0 else N_HANDS
            for p in range(count[side]):
                j = index[side, p]
                x = J[k, cols[j]]
                if x == 0.0:
                    continue
                g_sum[j] += x * r[k]
                for p2 in range(p, count[side]):
                    i = index[side, p2]
                    H_sum[j, i] += x * J[k, cols[i]]
        for j in range(c):
            fj = free[n, j]
            g[n, j] = g_sum[j] * fj + w_reg * reg[j] * fj
            for i in range(j, c):
                H[n, j, i] = H_sum[j, i] * fj * free[n, i]
                H[n, i, j] = H[n, j, i]
            H[n, j, j] += w_reg * fj


class BatchObjective:
    """:class:`~retarget_framework.objective.FrameObjective` over a row axis ``N``,
    evaluated by compiled kernels (:func:`_frame_residuals`) one row at a time.

    :meth:`evaluate` returns the residuals without the regularization; :meth:`normal_equations`
    adds it (diagonal, known in closed form), as the LM stage needs.
    """

    def __init__(self, robot: RobotKinematics, weights: ObjectiveWeights) -> None:
        self.q_anchor = robot.reference_commands[: robot.arm_dof].copy()  # as FrameObjective
        self.robot = robot
        self.weights = weights
        self.kinematics = BatchKinematics(robot)
        self.shoulder_width = robot.shoulder_width
        support = self.kinematics.support  # (F, A)
        self.side_columns = np.array(  # (H, A): the joints that move each arm's frames
            [support[[frame_index(r, h) for r in FRAME_ROLES]].any(axis=0) for h in range(N_HANDS)]
        )

    @staticmethod
    def _roles(terms: tuple[str, ...]) -> tuple[str, ...]:
        """The frame roles whose Jacobians the ``terms`` need."""
        arm, used = ARM_ROLE_TERMS & set(terms), set(terms)
        return tuple(
            role
            for role, needed in (
                ("shoulder", bool(arm)),
                ("elbow", bool(arm)),
                ("wrist", bool(arm or "bilateral" in used)),
                ("palm", "palm" in used),
            )
            if needed
        )

    def evaluate(
        self, q_arms: FloatArray, rt: RowTargets, terms: tuple[str, ...], jacobians: bool = True
    ) -> tuple[FloatArray, FloatArray | None]:
        """Residuals r (N, M) and, if asked, Jacobians (N, M, A), M = ROW_RESIDUALS_MAX: a
        row's residuals first, then zeros (rᵀr, Jᵀr and JᵀJ are those of the frame)."""
        q = np.ascontiguousarray(q_arms, dtype=np.float64)
        N, A = q.shape
        r = np.zeros((N, ROW_RESIDUALS_MAX))
        J = np.zeros((N, ROW_RESIDUALS_MAX, A) if jacobians else (0, 0, 0))
        _residuals(
            self.kinematics.chain, q, rt, np.arange(N), term_switches(terms),
            BatchKinematics.wanted(self._roles(terms)), jacobians, self.shoulder_width, r, J,
        )  # fmt: skip
        return r, (J if jacobians else None)

    def normal_equations(
        self,
        q_arms: FloatArray,
        rt: RowTargets,
        rows: np.ndarray,
        terms: tuple[str, ...],
        cols: np.ndarray,
        free: FloatArray,
        jacobians: bool = True,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Cost (N,), gradient (N, c) and Gauss-Newton matrix (N, c, c) of rows q (N, A)
        with targets ``rt[rows]``, over joints ``cols`` (c,) masked by ``free`` (N, c) 0/1,
        regularised toward the reference (:func:`_normal_equations`)."""
        q = np.ascontiguousarray(q_arms, dtype=np.float64)
        N, c = q.shape[0], cols.size
        cost = np.empty(N)
        g = np.empty((N, c) if jacobians else (0, c))
        H = np.empty((N, c, c) if jacobians else (0, c, c))
        _normal_equations(
            self.kinematics.chain, q, rt, np.ascontiguousarray(rows, dtype=np.int64),
            term_switches(terms), BatchKinematics.wanted(self._roles(terms)), jacobians,
            self.shoulder_width, np.ascontiguousarray(cols, dtype=np.int64),
            np.ascontiguousarray(free, dtype=np.float64), self.q_anchor[cols],
            max(self.weights.regularization, 0.0), self.side_columns, cost, g, H,
        )  # fmt: skip
        return cost, g, H

    def cost(
        self, q_arms: FloatArray, rt: RowTargets, terms: tuple[str, ...] = ALL_TERMS
    ) -> FloatArray:
        """(N,) full-objective values without regularization, as ``FrameObjective.cost``."""
        N = np.shape(q_arms)[0]
        none = np.zeros(0, dtype=np.int64)
        cost, _, _ = self.normal_equations(
            q_arms, rt, np.arange(N), terms, none, np.zeros((N, 0)), jacobians=False
        )
        return cost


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
        return np.linalg.solve(system, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:
        out = np.zeros_like(rhs)
        for i in range(rhs.shape[0]):
            try:
                out[i] = np.linalg.solve(system[i], rhs[i])
            except np.linalg.LinAlgError:
                out[i] = np.linalg.lstsq(system[i], rhs[i], rcond=None)[0]
        return out
