"""The per-frame geometric IK objective of the paper's eq. (14), with analytic Jacobians.

Every solver evaluates the same :class:`FrameObjective`, so residuals are comparable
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
from retarget_framework.objective_terms import (
    ALL_TERMS,
    ARM_ROW_TARGETS,
    ARM_ROWS_MAX,
    FrameTargets,
    ObjectiveWeights,
    arm_rows,
    arm_rows_work,
)
from retarget_framework.robot import RobotKinematics
from retarget_framework.types import LEFT, N_HANDS, RIGHT, FloatArray

ROW_TARGET_CACHE = 4  # FrameTargets objects whose compiled-kernel form ``stage_cost`` keeps


class FrameObjective:
    """Evaluates eq. (14) and its Jacobian w.r.t. the arm joints (A,) for one frame.

    ``terms`` selects the residual blocks of a stage; ``free`` (A,) masks the joints a stage
    may move (columns of fixed joints are zero); the regularization pulls free joints toward
    ``anchor`` (A,).
    """

    def __init__(self, robot: RobotKinematics, weights: ObjectiveWeights) -> None:
        import pinocchio as pin

        self._pin = pin
        self.robot = robot
        self.weights = weights
        self.model = robot.model
        self.data = robot.model.createData()
        self._q_full = robot.q_reference.copy()
        wrist_parent = [robot.model.frames[f].parentJoint for f in robot.frame_ids["wrist"]]
        arm_joint_ids = [robot.model.getJointId(n) for n in robot.command_names[: robot.arm_dof]]
        support: set[int] = set()
        for jid in wrist_parent:
            support.update(int(j) for j in robot.model.supports[jid])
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
        self._batch: BatchObjective | None = None  # compiled, cost only (``stage_cost``)
        self._row_targets: list[tuple[FrameTargets, RowTargets, bool]] = []
        self._row_zero = np.zeros(1, dtype=np.int64)
        self._all_columns = np.arange(A, dtype=np.int64)
        self._no_columns, self._no_free = np.zeros(0, dtype=np.int64), np.zeros((1, 0))
        self._arm_buffers = (
            np.zeros(ARM_ROW_TARGETS),  # targets of one side's arm terms
            np.zeros(6),  # their weights (0 = off)
            np.empty(ARM_ROWS_MAX),  # rows written by the kernel (copied out per side)
            np.empty((ARM_ROWS_MAX, A)),
            np.zeros((3, A)),  # the Jacobian argument of a cost-only evaluation
            arm_rows_work(A),
        )

    # -- kinematics -----------------------------------------------------------------------
    def _kinematics(self, q_arms: FloatArray, jacobians: bool) -> None:
        pin = self._pin
        self._q_full[self.robot.arm_q_index] = q_arms
        if jacobians:
            pin.computeJointJacobians(self.model, self.data, self._q_full)
            pin.updateFramePlacements(self.model, self.data)
        else:
            pin.framesForwardKinematics(self.model, self.data, self._q_full)

    def _frame(
        self, role: str, side: int, jacobians: bool
    ) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        """Position (3,), rotation (3, 3) and, if asked, the 6×A world-aligned Jacobian."""
        pin = self._pin
        fid = self.robot.frame_ids[role][side]
        placement = self.data.oMf[fid]
        J = None
        if jacobians:
            J6 = pin.getFrameJacobian(
                self.model, self.data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            )
            J = np.asarray(J6)[:, self.robot.arm_v_index]
        return np.asarray(placement.translation), np.asarray(placement.rotation), J

    def rotations(self, q_arms: FloatArray, role: str) -> FloatArray:
        """Rotations (H, 3, 3) of a frame role ("wrist", "palm", ...) at arms ``q_arms`` (A,)."""
        self._kinematics(q_arms, jacobians=False)
        return np.array([self.data.oMf[fid].rotation for fid in self.robot.frame_ids[role]])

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
        """Stacked residual r (m,) and, if asked, Jacobian (m, A) with fixed columns zeroed."""
        terms = set(terms)
        w = self.weights
        self._kinematics(q_arms, jacobians)
        rows: list[FloatArray] = []
        jac_rows: list[FloatArray] = []
        A = self.robot.arm_dof

        # Called ~10⁵ times per sequence by the per-frame solvers: plain float math and
        # no shape normalisation (every caller passes (k,) residuals and (k, A) blocks).
        def add(r: FloatArray, J: FloatArray | None, weight: float) -> None:
            if weight <= 0.0:
                return
            s = math.sqrt(weight)
            rows.append(s * r)
            if jacobians:
                assert J is not None
                jac_rows.append(s * J)

        wrists: dict[int, tuple[FloatArray, FloatArray | None]] = {}
        # Buffers of the compiled arm terms, allocated once (evaluate runs ~10⁵ times).
        arm_target, arm_weight, arm_r, arm_J, no_jacobian, arm_work = self._arm_buffers
        for side in (LEFT, RIGHT):
            if not ft.active[side]:
                continue
            pS, _, JS = self._frame("shoulder", side, jacobians)
            pE, _, JE = self._frame("elbow", side, jacobians)
            pW, _, JW = self._frame("wrist", side, jacobians)
            wrists[side] = (pW, None if JW is None else JW[:3])
            # The arm terms, compiled; a term that is off has weight 0 (what add skips).
            arm_weight[:] = 0.0
            for k, (term, values, lam, sl) in enumerate(
                (
                    ("upper_arm", ft.upper_arm, w.upper_arm, slice(0, 3)),
                    ("forearm", ft.forearm, w.forearm, slice(3, 6)),
                    ("flexion", ft.flexion, w.flexion, slice(6, 7)),
                    ("bend", ft.bend_dir, w.bend, slice(7, 10)),
                    ("position", ft.wrist_position, w.position, slice(10, 13)),
                    ("position", ft.elbow_position, w.position, slice(13, 16)),
                )
            ):
                if term in terms and values is not None:
                    arm_target[sl] = values[side]
                    arm_weight[k] = lam
            if ft.bend_weight is None:
                arm_weight[3] = 0.0
            else:
                arm_weight[3] *= float(ft.bend_weight[side])
            n = arm_rows(
                np.ascontiguousarray(pS), np.ascontiguousarray(pE), np.ascontiguousarray(pW),
                no_jacobian if JS is None else np.ascontiguousarray(JS[:3]),
                no_jacobian if JE is None else np.ascontiguousarray(JE[:3]),
                no_jacobian if JW is None else np.ascontiguousarray(JW[:3]),
                jacobians, arm_target, arm_weight, arm_work, arm_r, arm_J,
            )  # fmt: skip
            if n:
                rows.append(arm_r[:n].copy())
                if jacobians:
                    jac_rows.append(arm_J[:n].copy())
            if "palm" in terms:
                _, R, JP = self._frame("palm", side, jacobians)
                rel = ft.palm_rotation[side].T @ R
                e = np.asarray(self._pin.log3(rel))
                Je = None
                if jacobians:
                    assert JP is not None
                    Je = np.asarray(self._pin.Jlog3(rel)) @ (R.T @ JP[3:])
                add(e, Je, w.palm * float(ft.palm_weight[side]))
        if (
            "bilateral" in terms
            and ft.relation is not None
            and ft.bilateral_weight > 0.0
            and len(wrists) == N_HANDS
        ):
            (pL, JL), (pR, JR) = wrists[LEFT], wrists[RIGHT]
            d = self.shoulder_width
            dy, dz = pR[1] - pL[1], pR[2] - pL[2]
            sign = 1.0 if dy >= 0.0 else -1.0
            Jx = Jz = None
            if jacobians:
                assert JL is not None and JR is not None
                Jx = (sign * (JR[1] - JL[1]) / d)[None, :]
                Jz = ((JR[2] - JL[2]) / d)[None, :]
            weight = ft.bilateral_weight
            add(np.array([abs(dy) / d - ft.relation[0]]), Jx, w.bilateral_x * weight)
            add(np.array([dz / d - ft.relation[1]]), Jz, w.bilateral_y * weight)
        if regularize and w.regularization > 0.0:
            add((q_arms - anchor) * free, self._eye_A * free, w.regularization)
        r = np.concatenate(rows) if rows else np.zeros(0)
        if not jacobians:
            return r, None
        J = np.vstack(jac_rows) if jac_rows else np.zeros((0, A))
        J[:, ~free] = 0.0
        return r, J

    # -- cost only, compiled ---------------------------------------------------------------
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

        Computed by the compiled row kernel of :mod:`retarget_framework.batch_objective`
        (the same terms, on the robot's chains instead of Pinocchio: equal to rounding,
        and faster: ``benchmarks/run.py``, "Measured"): the per-frame solvers evaluate it
        dozens of times per frame, for step acceptance and candidate ranking.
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
