"""The per-frame view of the paper's eq. (14), with analytic Jacobians: one frame's row of
the compiled :class:`~retarget_framework.batch_objective.BatchObjective`.

Every solver evaluates the same objective (the per-frame ones through
:class:`FrameObjective`, ``batched`` on its rows directly), so residuals are comparable
across solvers. The objective is a sum of squared residual blocks ``r_i(q)``; each block
is scaled by the square root of its weight, so ``cost = ||r||²``:

====================  ==========================================  ===========
term                  residual                                    units
====================  ==========================================  ===========
``upper_arm``         u_R(q) - u*                                  unit vector
``forearm``           f_R(q) - f*                                  unit vector
``bend``              sqrt(w_b) (b_R(q) - b*)                      unit vector
``flexion``           theta_R(q) - theta*                          rad
``palm``              log(R*ᵀ R_R(q))                              rad
``position``          p_R(q) - p* (elbow, wrist; baseline only)    m
``bilateral``         r_x^R - r_x^H, r_y^R - r_y^H                 shoulder widths
``regularization``    q - q_anchor (free joints)                   rad
====================  ==========================================  ===========
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from retarget_framework.batch_objective import BatchObjective, RowTargets
from retarget_framework.objective_terms import ALL_TERMS, FrameTargets, ObjectiveWeights
from retarget_framework.robot import RobotKinematics
from retarget_framework.types import N_HANDS, FloatArray

ROW_TARGET_CACHE = 4  # FrameTargets objects whose one-row form the objective keeps


class FrameObjective:
    """Evaluates eq. (14) and its Jacobian w.r.t. the arm joints (A,) for one frame.

    ``terms`` selects the residual blocks of a stage; ``free`` (A,) masks the joints a stage
    may move (columns of fixed joints are zero); the regularization pulls free joints toward
    ``anchor`` (A,). Every value is the one-row case of the compiled
    :class:`~retarget_framework.batch_objective.BatchObjective` (its kinematics, residuals
    and Jacobians), so the per-frame and the batched solvers minimise one implementation.
    """

    def __init__(self, robot: RobotKinematics, weights: ObjectiveWeights) -> None:
        self.robot = robot
        self.weights = weights
        model = robot.model
        wrist_parent = [model.frames[f].parentJoint for f in robot.frame_ids["wrist"]]
        arm_joint_ids = [model.getJointId(n) for n in robot.command_names[: robot.arm_dof]]
        support: set[int] = set()
        for jid in wrist_parent:
            support.update(int(j) for j in model.supports[jid])
        # Proximal joints move the wrist centre; distal (wrist) joints only orient the hand.
        self.proximal = np.array([jid in support for jid in arm_joint_ids])
        self.side_mask = np.zeros((N_HANDS, robot.arm_dof), dtype=bool)
        for side in range(N_HANDS):
            self.side_mask[side, robot.arm_slice(side)] = True
        # Every stage regularises toward the reference configuration (the paper's common
        # initialisation): where the targets leave a direction free — the upper-arm twist
        # of a straight arm — every frame resolves it the same way, so the free joints do
        # not wander from frame to frame with the noise in the targets.
        self.q_anchor = robot.reference_commands[: robot.arm_dof].copy()
        self.shoulder_width = robot.shoulder_width
        self._eye_A = np.eye(robot.arm_dof)  # regularization Jacobian: columns masked by free
        A = robot.arm_dof
        # Built on first use: a robot the compiled chains reject (robot_check) still gets
        # its joint masks.
        self._batch: BatchObjective | None = None
        self._row_targets: list[tuple[FrameTargets, RowTargets, bool]] = []
        self._row_zero = np.zeros(1, dtype=np.int64)
        self._all_columns = np.arange(A, dtype=np.int64)
        self._no_columns, self._no_free = np.zeros(0, dtype=np.int64), np.zeros((1, 0))
        self._nan_palm = np.full(3, math.nan), np.full((3, A), math.nan)

    def rotations(self, q_arms: FloatArray, role: str) -> FloatArray:
        """Rotations (H, 3, 3) of a frame role ("wrist", "palm", ...) at arms ``q_arms`` (A,)."""
        return self.robot.frame_rotations_batch(q_arms, role)[0]

    # -- objective ------------------------------------------------------------------------
    def evaluate(
        self,
        q_arms: FloatArray,
        ft: FrameTargets,
        terms: Iterable[str],
        free: np.ndarray,
        anchor: FloatArray,
        jacobians: bool = True,
        regularize: bool = True,
    ) -> tuple[FloatArray, FloatArray | None]:
        """Stacked residual r (m,) and, if asked, Jacobian (m, A) with fixed columns zeroed:
        :meth:`BatchObjective.frame_residuals
        <retarget_framework.batch_objective.BatchObjective.frame_residuals>` (the blocks of
        the module docstring's table, per arm then bilateral), then the regularization."""
        batch, rt, nan_palm = self._compiled(ft)
        terms = tuple(terms)
        w = self.weights
        r, J = batch.frame_residuals(q_arms, rt, terms, jacobians)
        more: list[tuple[FloatArray, FloatArray]] = []  # (rows, their Jacobian)
        if nan_palm and "palm" in terms:
            # An active arm's palm with a NaN weight: NaN rows, as a NaN target gives (the
            # kernel writes no row for a weight that is not positive).
            more.append(self._nan_palm)
        if regularize and w.regularization > 0.0:
            s = math.sqrt(w.regularization)
            more.append((s * ((q_arms - anchor) * free), s * (self._eye_A * free)))
        if more:
            r = np.concatenate([r, *(rows for rows, _ in more)])
            J = None if J is None else np.vstack([J, *(jac for _, jac in more)])
        if J is None:
            return r, None
        J[:, ~free] = 0.0
        return r, J

    # -- cost only ------------------------------------------------------------------------
    def cost(self, q_arms: FloatArray, ft: FrameTargets, terms: Iterable[str] = ALL_TERMS) -> float:
        """Full-objective value (no regularization) — the residual every solver reports."""
        return self._compiled_cost(q_arms, ft, terms, None, None)

    def stage_cost(
        self,
        q_arms: FloatArray,
        ft: FrameTargets,
        terms: Iterable[str],
        free: np.ndarray,
        anchor: FloatArray,
    ) -> float:
        """rᵀr of :meth:`evaluate` (q_arms, ft, terms, free, anchor) without Jacobians.

        Summed inside the compiled kernel (:meth:`BatchObjective.normal_equations
        <retarget_framework.batch_objective.BatchObjective.normal_equations>` without
        Jacobians, the regularization in closed form) rather than from the stacked rows:
        the per-frame solvers evaluate it dozens of times per frame, for step acceptance
        and candidate ranking.
        """
        return self._compiled_cost(q_arms, ft, terms, free, anchor)

    def _compiled_cost(
        self,
        q_arms: FloatArray,
        ft: FrameTargets,
        terms: Iterable[str],
        free: np.ndarray | None,
        anchor: FloatArray | None,
    ) -> float:
        """``free`` None: no regularization at all (no joint columns, so a non-finite
        joint no term uses stays out of the sum, as in ``evaluate(regularize=False)``)."""
        batch, rt, nan_palm = self._compiled(ft)
        terms = tuple(terms)
        if nan_palm and "palm" in terms:
            return math.nan  # evaluate adds an active arm's palm rows with a NaN weight
        A = self.robot.arm_dof
        if free is None:
            cols, free_rows = self._no_columns, self._no_free
        else:
            cols, free_rows = self._all_columns, np.asarray(free, dtype=np.float64).reshape(1, A)
        cost, _, _ = batch.normal_equations(
            np.asarray(q_arms, dtype=np.float64).reshape(1, A),
            rt,
            self._row_zero,
            terms,
            cols,
            free_rows,
            jacobians=False,
            anchor=None if anchor is None else np.asarray(anchor, dtype=np.float64),
        )
        return float(cost[0])

    def _compiled(self, ft: FrameTargets) -> tuple[BatchObjective, RowTargets, bool]:
        """The compiled objective (built on first use), ``ft`` as its one-row targets, and
        whether an active arm has a NaN palm weight; converted once per FrameTargets
        object (a frame's solve reuses a few of them). A FrameTargets is treated as
        immutable: make a new one (``ft._replace``) to change targets, as the solvers do,
        rather than writing into its arrays."""
        if self._batch is None:
            self._batch = BatchObjective(self.robot, self.weights)
        for known, rt, nan_palm in self._row_targets:
            if known is ft:
                return self._batch, rt, nan_palm
        rt = RowTargets.from_frame(ft, self.weights)
        nan_palm = bool(np.any(np.asarray(ft.active, dtype=bool) & np.isnan(ft.palm_weight)))
        # Holding ``ft`` keeps its identity unique while it is cached.
        self._row_targets = [(ft, rt, nan_palm), *self._row_targets[: ROW_TARGET_CACHE - 1]]
        return self._batch, rt, nan_palm
