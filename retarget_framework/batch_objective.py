"""The IK objective of eq. (14) over a row axis, compiled: the one implementation of it.

:class:`BatchObjective` evaluates the residual blocks of :mod:`retarget_framework.objective`
(its table) with a leading row axis ``N`` (a row is a frame, or a frame × initialization
candidate), by one compiled kernel per row (:func:`_frame_residuals`). Per row it runs the
arm chains' forward kinematics and analytic Jacobians
(:func:`~retarget_framework.batch_kinematics.chain_row`, no Pinocchio call), the residuals
(the arm rows of :func:`~retarget_framework.objective_terms.arm_rows`, the palm's log map,
the bilateral relation) and, for Levenberg-Marquardt, the normal equations. A term that
does not apply to a row (inactive arm, absent target, straight arm) has weight 0 and
writes no residual, as if the block were omitted.

The ``batched`` solver runs its whole LM on it; the per-frame solvers evaluate its
one-row case through :class:`~retarget_framework.objective.FrameObjective` (residuals and
Jacobians from :meth:`BatchObjective.frame_residuals`, costs from
:meth:`BatchObjective.normal_equations`).
"""

from __future__ import annotations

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
from retarget_framework.jit import jit
from retarget_framework.objective_terms import (
    ALL_TERMS,
    ARM_ROW_TARGETS,
    ARM_ROWS_MAX,
    ARM_TERMS,
    FrameTargets,
    ObjectiveWeights,
    arm_rows,
    arm_rows_work,
    put_rows,
)
from retarget_framework.robot import RobotKinematics
from retarget_framework.so3 import jlog3_row, log3_row
from retarget_framework.types import LEFT, N_HANDS, RIGHT, FloatArray, GeometricTargets

# Role indices of the frame axis (frame = role · H + side), constants of the kernels.
SHOULDER_FRAME, ELBOW_FRAME = FRAME_ROLES.index("shoulder"), FRAME_ROLES.index("elbow")
WRIST_FRAME, PALM_FRAME = FRAME_ROLES.index("wrist"), FRAME_ROLES.index("palm")
ARM_ROLE_TERMS = set(ARM_TERMS)  # terms that differentiate the shoulder, elbow and wrist


def finite_targets(targets: GeometricTargets, start: int, stop: int) -> np.ndarray:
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
    def from_targets(
        cls,
        targets: GeometricTargets,
        weights: ObjectiveWeights,
        frames: np.ndarray | None = None,
    ) -> RowTargets:
        """One row per frame of ``targets`` (or per entry of ``frames`` (N,), in that
        order); non-finite target values become 0 (the solver flags such frames with
        :func:`finite_targets`)."""

        def rows(a: np.ndarray | None) -> np.ndarray | None:
            return a if a is None or frames is None else a[frames]

        return cls._build(
            weights,
            active=targets.active if frames is None else targets.active[frames],
            palm_rotation=rows(targets.palm_rotation_robot),
            palm_weight=rows(targets.palm_weight),
            upper_arm=rows(targets.upper_arm_dir_robot),
            forearm=rows(targets.forearm_dir_robot),
            flexion=rows(targets.elbow_flexion_rad),
            bend_dir=rows(targets.elbow_bend_dir_robot),
            bend_weight=rows(targets.elbow_bend_weight),
            elbow_position=rows(targets.elbow_position_robot),
            wrist_position=rows(targets.wrist_position_robot),
            relation=rows(targets.wrist_relation),
            bilateral_weight=rows(targets.bilateral_weight),
            keep_nan=False,
        )

    @classmethod
    def from_frame(cls, ft: FrameTargets, weights: ObjectiveWeights) -> RowTargets:
        """One row from one frame's targets. Non-finite target values stay: a term that
        applies with such a target gives a NaN cost, as in ``FrameObjective.evaluate``."""

        def row(a: FloatArray | None) -> FloatArray | None:
            return None if a is None else np.asarray(a, dtype=np.float64)[None]

        return cls._build(
            weights,
            active=np.asarray(ft.active)[None],
            palm_rotation=row(ft.palm_rotation),
            palm_weight=row(ft.palm_weight),
            upper_arm=row(ft.upper_arm),
            forearm=row(ft.forearm),
            flexion=row(ft.flexion),
            bend_dir=row(ft.bend_dir),
            bend_weight=row(ft.bend_weight),
            elbow_position=row(ft.elbow_position),
            wrist_position=row(ft.wrist_position),
            relation=row(ft.relation),
            bilateral_weight=np.array([ft.bilateral_weight], dtype=np.float64),
            keep_nan=True,
        )

    @classmethod
    def _build(
        cls,
        weights: ObjectiveWeights,
        *,
        active: np.ndarray,
        palm_rotation: FloatArray | None,
        palm_weight: FloatArray | None,
        upper_arm: FloatArray | None,
        forearm: FloatArray | None,
        flexion: FloatArray | None,
        bend_dir: FloatArray | None,
        bend_weight: FloatArray | None,
        elbow_position: FloatArray | None,
        wrist_position: FloatArray | None,
        relation: FloatArray | None,
        bilateral_weight: FloatArray | None,
        keep_nan: bool,
    ) -> RowTargets:
        """Rows from (N, ...) arrays of the GeometricTargets fields (None: absent)."""
        active = np.asarray(active, dtype=bool)
        N = active.shape[0]
        on = active.astype(np.float64)

        def term(values: FloatArray | None, shape: tuple[int, ...]) -> tuple[FloatArray, bool]:
            if values is None:
                return np.zeros(shape), False
            v = np.asarray(values, dtype=np.float64)
            return (v if keep_nan else np.nan_to_num(v)), True

        def weight(present: bool, lam: float, per_frame: FloatArray | None = None) -> FloatArray:
            if not present or lam <= 0.0:
                return np.zeros((N, N_HANDS))
            w = lam * on
            return w if per_frame is None else np.maximum(w * per_frame, 0.0)

        upper, has_u = term(upper_arm, (N, N_HANDS, 3))
        fore, has_f = term(forearm, (N, N_HANDS, 3))
        bend, has_b = term(bend_dir, (N, N_HANDS, 3))
        has_b = has_b and bend_weight is not None
        bend_w = (
            np.zeros((N, N_HANDS)) if bend_weight is None else np.asarray(bend_weight, np.float64)
        )
        flex, has_t = term(flexion, (N, N_HANDS))
        wrist, has_w = term(wrist_position, (N, N_HANDS, 3))
        elbow, has_e = term(elbow_position, (N, N_HANDS, 3))
        rel, has_r = term(relation, (N, 2))
        palm_w = (
            np.ones((N, N_HANDS)) if palm_weight is None else np.asarray(palm_weight, np.float64)
        )
        bil = np.zeros(N) if bilateral_weight is None else np.asarray(bilateral_weight, np.float64)
        bil = np.where(has_r & (bil > 0.0) & active.all(axis=1), bil, 0.0)
        return cls(
            upper_arm=upper,
            forearm=fore,
            bend_dir=bend,
            flexion=flex,
            wrist_position=wrist,
            elbow_position=elbow,
            palm_rotation=np.asarray(palm_rotation, dtype=np.float64),
            relation=rel,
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
# per side the arm terms (objective_terms.arm_rows) and the palm, then the two bilateral rows.
TERM_BLOCKS = ("upper_arm", "forearm", "flexion", "bend", "wrist", "elbow", "palm",
               "bilateral_x", "bilateral_y")  # fmt: skip
ROW_RESIDUALS_MAX = N_HANDS * (ARM_ROWS_MAX + 3) + 2  # residual rows one frame can have


def term_switches(terms: tuple[str, ...]) -> FloatArray:
    """(TERM_BLOCKS,) 1.0 for the blocks of objective ``terms``, 0.0 for the others."""
    on = {"position": ("wrist", "elbow"), "bilateral": ("bilateral_x", "bilateral_y")}
    blocks = {block for term in terms for block in on.get(term, (term,))}
    return np.array([1.0 if block in blocks else 0.0 for block in TERM_BLOCKS])


# Compiled on its own, not inlined (jit_inline) into its two callers: numba inlines by
# deep-copying the callee's IR per call site, and this one holds the inlined chain and arm
# rows; inlined, compiling _normal_equations and _residuals alone took longer than the
# cold-start bound allows a whole first run (+30 s over a warm run, measured by
# benchmarks/cold_start.py), while called it costs the batched solver a small part of its
# throughput (one call per row, its scratch passed as tuples of arrays; benchmarks/run.py).
@jit
def _frame_residuals(
    chain: Chain, q: FloatArray, rt: RowTargets, i: int, on: FloatArray, want: np.ndarray,
    jacobians: bool, shoulder_width: float, kin: tuple, arm: tuple,
    r: FloatArray, J: FloatArray, row_side: np.ndarray,
) -> int:  # fmt: skip
    """Residuals of row ``i`` of ``rt`` at q (A,) into r (ROW_RESIDUALS_MAX,) and, if
    ``jacobians``, J (ROW_RESIDUALS_MAX, A); returns the rows written. The terms are those
    of the module docstring (the arm rows, the palm's log map, the bilateral relation),
    weighted by ``rt``'s per-row weights times ``on``; a term of weight 0 writes no row.
    ``row_side`` gets each row's arm (-1: both). ``kin`` and ``arm`` are the scratch of
    :func:`_scratch`."""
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
            log3_row(rel, palm_e)
            if jacobians:  # d log / dq = Jlog3 · Rᵀ · J_ω
                jlog3_row(palm_e, Jl)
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
    count: np.ndarray,
) -> None:  # fmt: skip
    """:func:`_frame_residuals` for rows q (N, A) of targets ``rt[rows]`` into r (N, M) and
    J (N, M, A), M = ROW_RESIDUALS_MAX, rows past a frame's residuals left zero; ``count``
    (N,) gets each frame's number of residuals."""
    A = q.shape[1]
    kin, arm = _scratch(chain, A)
    rn, Jn = np.empty(ROW_RESIDUALS_MAX), np.empty((ROW_RESIDUALS_MAX, A))
    row_side = np.empty(ROW_RESIDUALS_MAX, dtype=np.int64)
    for n in range(q.shape[0]):
        m = _frame_residuals(
            chain, q[n], rt, rows[n], on, want, jacobians, shoulder_width, kin, arm,
            rn, Jn, row_side,
        )  # fmt: skip
        count[n] = m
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
    """Eq. (14) over a row axis ``N``, evaluated by compiled kernels
    (:func:`_frame_residuals`) one row at a time.

    :meth:`evaluate` and :meth:`frame_residuals` (its one-row case) return the residuals
    without the regularization; :meth:`normal_equations` adds it (diagonal, known in
    closed form), as the LM stage needs.
    """

    def __init__(self, robot: RobotKinematics, weights: ObjectiveWeights) -> None:
        self.q_anchor = robot.reference_commands[: robot.arm_dof].copy()  # the reference
        self.robot = robot
        self.weights = weights
        self.kinematics = BatchKinematics(robot)
        self.shoulder_width = robot.shoulder_width
        self._switch_cache: dict[tuple[str, ...], tuple[FloatArray, np.ndarray]] = {}
        support = self.kinematics.support  # (F, A)
        self.side_columns = np.array(  # (H, A): the joints that move each arm's frames
            [support[[frame_index(r, h) for r in FRAME_ROLES]].any(axis=0) for h in range(N_HANDS)]
        )

    def _switches(self, terms: tuple[str, ...]) -> tuple[FloatArray, np.ndarray]:
        """The kernels' term switches and wanted frames for ``terms``, built once per tuple
        (the per-frame solvers ask ~10⁵ times per sequence for a handful of tuples)."""
        key = tuple(sorted(terms))
        found = self._switch_cache.get(key)
        if found is None:
            found = (term_switches(key), BatchKinematics.wanted(self._roles(key)))
            self._switch_cache[key] = found
        return found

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
        r, J, _ = self._padded(q_arms, rt, terms, jacobians)
        return r, J

    def frame_residuals(
        self, q_arms: FloatArray, rt: RowTargets, terms: tuple[str, ...], jacobians: bool = True
    ) -> tuple[FloatArray, FloatArray | None]:
        """The one-row case of :meth:`evaluate`: residuals r (m,) and, if asked, Jacobian
        (m, A) of configuration q (A,) with one-row targets ``rt``, only the rows the frame
        has (the per-frame view, :meth:`FrameObjective.evaluate
        <retarget_framework.objective.FrameObjective.evaluate>`)."""
        q = np.asarray(q_arms, dtype=np.float64).reshape(1, -1)
        r, J, count = self._padded(q, rt, terms, jacobians)
        m = int(count[0])
        return r[0, :m], (None if J is None else J[0, :m])

    def _padded(
        self, q_arms: FloatArray, rt: RowTargets, terms: tuple[str, ...], jacobians: bool
    ) -> tuple[FloatArray, FloatArray | None, np.ndarray]:
        """Padded residuals (N, M), Jacobians (N, M, A) or None, and rows per frame (N,)."""
        q = np.ascontiguousarray(q_arms, dtype=np.float64)
        N, A = q.shape
        r = np.zeros((N, ROW_RESIDUALS_MAX))
        J = np.zeros((N, ROW_RESIDUALS_MAX, A) if jacobians else (0, 0, 0))
        count = np.zeros(N, dtype=np.int64)
        _residuals(
            self.kinematics.chain, q, rt, np.arange(N), *self._switches(terms), jacobians,
            self.shoulder_width, r, J, count,
        )  # fmt: skip
        return r, (J if jacobians else None), count

    def normal_equations(
        self,
        q_arms: FloatArray,
        rt: RowTargets,
        rows: np.ndarray,
        terms: tuple[str, ...],
        cols: np.ndarray,
        free: FloatArray,
        jacobians: bool = True,
        anchor: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Cost (N,), gradient (N, c) and Gauss-Newton matrix (N, c, c) of rows q (N, A)
        with targets ``rt[rows]``, over joints ``cols`` (c,) masked by ``free`` (N, c) 0/1,
        regularised toward ``anchor`` (A,) (default the reference, :attr:`q_anchor`)
        (:func:`_normal_equations`)."""
        anchor = self.q_anchor if anchor is None else np.asarray(anchor, dtype=np.float64)
        q = np.ascontiguousarray(q_arms, dtype=np.float64)
        N, c = q.shape[0], cols.size
        cost = np.empty(N)
        g = np.empty((N, c) if jacobians else (0, c))
        H = np.empty((N, c, c) if jacobians else (0, c, c))
        _normal_equations(
            self.kinematics.chain, q, rt, np.ascontiguousarray(rows, dtype=np.int64),
            *self._switches(terms), jacobians,
            self.shoulder_width, np.ascontiguousarray(cols, dtype=np.int64),
            np.ascontiguousarray(free, dtype=np.float64), np.ascontiguousarray(anchor[cols]),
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
