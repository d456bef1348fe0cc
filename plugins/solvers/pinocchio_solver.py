"""``pinocchio``: the project's own box-constrained Levenberg-Marquardt, one frame at a time,
on the objective's analytic Jacobians (:meth:`FrameObjective.evaluate
<retarget_framework.objective.FrameObjective.evaluate>`; the name is from when those were
Pinocchio's frame Jacobians)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from retarget_framework.ik.config import SolverConfig
from retarget_framework.ik.frame_solver import FrameIKSolver
from retarget_framework.ik.schedule import Stage, stage_tolerance
from retarget_framework.objective import FrameObjective
from retarget_framework.objective_terms import FrameTargets
from retarget_framework.types import FloatArray

DAMPING_INITIAL = 1e-3  # LM damping μ at the start of a stage [cost / rad²]
DAMPING_MIN, DAMPING_MAX = 1e-9, 1e6
STEP_TOLERANCE_RAD = 1e-9  # a step shorter than this ends the stage [rad]


@dataclass
class PinocchioSolverConfig(SolverConfig):
    _target_: str = "retarget_plugins.solvers.pinocchio_solver.PinocchioSolver"


class PinocchioSolver(FrameIKSolver):
    """Levenberg-Marquardt with the step projected onto the joint-limit box.

    Joints at a bound whose gradient pushes outward are frozen for the step (an active
    set), so a projected step never stalls against a limit it cannot leave.
    """

    def __init__(self, **config: object) -> None:
        config.pop("_target_", None)
        super().__init__(None, **config)

    def run_stage(
        self, objective: FrameObjective, q: FloatArray, ft: FrameTargets, stage: Stage
    ) -> tuple[FloatArray, bool]:
        robot = objective.robot
        lo, hi = robot.arm_lower, robot.arm_upper
        if not stage.free.any():
            return q, True
        anchor = objective.q_anchor
        tolerance = stage_tolerance(self.config, stage.name)
        mu = DAMPING_INITIAL
        r, J = objective.evaluate(q, ft, stage.terms, stage.free, anchor)
        assert J is not None
        cost = float(r @ r)
        for _ in range(self.config.max_iterations):
            g = J.T @ r
            at_lower = (q <= lo + 1e-12) & (g > 0)
            at_upper = (q >= hi - 1e-12) & (g < 0)
            free = stage.free & ~at_lower & ~at_upper
            if not free.any():
                return q, True
            Jf = J[:, free]
            H = Jf.T @ Jf
            step = np.zeros_like(q)
            while True:
                try:
                    step[free] = -np.linalg.solve(H + mu * np.eye(H.shape[0]), g[free])
                except np.linalg.LinAlgError:
                    mu = min(mu * 10.0, DAMPING_MAX)
                    continue
                q_new = np.clip(q + step, lo, hi)
                # The trial carries its Jacobian: most trials are accepted, and the next
                # iteration needs J there (one kinematics pass instead of two).
                r_new, J_new = objective.evaluate(q_new, ft, stage.terms, stage.free, anchor)
                cost_new = float(r_new @ r_new)
                if cost_new < cost or mu >= DAMPING_MAX:
                    break
                mu = min(mu * 10.0, DAMPING_MAX)
            if cost_new >= cost:
                return q, True
            decrease = cost - cost_new
            moved = float(np.max(np.abs(q_new - q)))
            q = q_new
            mu = max(mu / 10.0, DAMPING_MIN)
            r, J, cost = r_new, J_new, cost_new
            assert J is not None
            if decrease < tolerance or moved < STEP_TOLERANCE_RAD:
                return q, True
        return q, False

    def __repr__(self) -> str:
        c = self.config
        return (
            f"PinocchioSolver(candidates={c.candidates}, max_iterations={c.max_iterations}, "
            f"bilateral={c.bilateral}, weights={c.weights})"
        )
