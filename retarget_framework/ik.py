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

from abc import abstractmethod
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from retarget_framework.errors import ConfigError, SolverError
from retarget_framework.objective import (
    ALL_TERMS,
    ARM_TERMS,
    FrameObjective,
    FrameTargets,
    ObjectiveWeights,
    frame_targets,
)
from retarget_framework.progress import progress
from retarget_framework.robot import RobotKinematics
from retarget_framework.stages.ik_solver import IKSolver
from retarget_framework.types import N_HANDS, FloatArray, GeometricTargets, IKResult

STAGE_NAMES = ("arm", "bilateral", "palm", "full")
LIMIT_SLACK_RAD = 1e-9  # a candidate further outside the limits than this is invalid [rad]
TIE_BREAK_PER_RAD2 = 1e-6  # preference for configurations near the reference [cost / rad²]
COST_TIE = 1e-9  # candidates within this of the best cost are ties [cost]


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
        bilateral: run stage 2 (the bilateral relation) on bilateral frames.
        seed: seed of the start library (the same library for every frame).
    """

    weights: ObjectiveWeights = field(default_factory=ObjectiveWeights)
    candidates: int = 6
    library_size: int = 2048
    max_iterations: int = 40
    tolerance: float = 1e-10
    bilateral: bool = True
    seed: int = 0


class Stage(NamedTuple):
    name: str
    terms: tuple[str, ...]
    free: np.ndarray  # (A,) bool: joints this stage may move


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
        self.upper_arm = _unit(feats.elbow - feats.shoulder)  # (S, H, 3)
        self.forearm = _unit(feats.wrist - feats.elbow)
        self.elbow_rel = feats.elbow - feats.shoulder  # (S, H, 3) [m]
        self.wrist_rel = feats.wrist - feats.shoulder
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
        w = self.objective.weights
        cost = np.zeros((self.q.shape[0], N_HANDS))
        if ft.upper_arm is not None:
            cost += w.upper_arm * np.sum((self.upper_arm - ft.upper_arm) ** 2, axis=-1)
        if ft.forearm is not None:
            cost += w.forearm * np.sum((self.forearm - ft.forearm) ** 2, axis=-1)
        if ft.elbow_position is not None:
            target = ft.elbow_position - self.shoulder_ref
            cost += w.position * np.sum((self.elbow_rel - target) ** 2, axis=-1)
        if ft.wrist_position is not None:
            target = ft.wrist_position - self.shoulder_ref
            cost += w.position * np.sum((self.wrist_rel - target) ** 2, axis=-1)
        cost += self.ref_distance[:, None]
        starts = [self.q_ref.copy()]
        order = np.argsort(cost, axis=0, kind="stable")  # (S, H)
        for rank in range(count - 1):
            q = self.q_ref.copy()
            for side in range(N_HANDS):
                if ft.active[side]:
                    cols = self.side_mask[side] & self.proximal
                    q[cols] = self.q[order[rank, side], cols]
            starts.append(q)
        return np.array(starts)

    def best_distal(self, q: FloatArray, ft: FrameTargets) -> FloatArray:
        """``q`` with each active side's distal joints set to the library entry whose
        wrist-to-palm rotation is nearest the one the palm target needs."""
        robot = self.objective.robot
        wrist_rot = robot.frame_rotations_batch(q[None], "wrist")[0]  # (H, 3, 3)
        out = q.copy()
        for side in range(N_HANDS):
            if not ft.active[side] or ft.palm_weight[side] <= 0.0:
                continue
            needed = wrist_rot[side].T @ ft.palm_rotation[side]
            # ||A - B||_F² = 6 - 2 tr(AᵀB): rank by the trace.
            score = -np.einsum("ij,sij->s", needed, self.wrist_to_palm[:, side])
            score += self.ref_distance
            cols = self.side_mask[side] & ~self.proximal
            candidate = out.copy()
            candidate[cols] = self.q[int(np.argmin(score)), cols]
            keep = self.objective.cost(out, ft, ("palm",))
            if self.objective.cost(candidate, ft, ("palm",)) < keep:
                out = candidate
        return out


def _unit(v: FloatArray) -> FloatArray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


class FrameIKSolver(IKSolver):
    """Template: frames × candidates × stages, with the stage step left to the subclass."""

    def __init__(self, config: SolverConfig | None = None, **overrides: object) -> None:
        self.config = config if config is not None else SolverConfig()
        for key, value in overrides.items():
            if not hasattr(self.config, key):
                raise ConfigError(f"unknown solver option {key!r}")
            if key == "weights" and not isinstance(value, ObjectiveWeights):
                value = ObjectiveWeights(**dict(value))  # type: ignore[call-overload]
            setattr(self.config, key, value)
        if self.config.max_iterations < 1:
            raise ConfigError(
                f"solver.max_iterations must be >= 1, got {self.config.max_iterations}"
            )

    @abstractmethod
    def run_stage(
        self, objective: FrameObjective, q: FloatArray, ft: FrameTargets, stage: Stage
    ) -> tuple[FloatArray, bool]:
        """Lower the stage objective from ``q`` (A,), moving only ``stage.free``, in limits.

        Returns the new configuration and whether the stage met its tolerance within the
        iteration budget.
        """

    def prepare(self, robot: RobotKinematics) -> None:
        """Build per-robot state once per sequence (e.g. a Placo solver)."""

    def solve_frame(
        self, objective: FrameObjective, ft: FrameTargets, library: StartLibrary
    ) -> tuple[FloatArray, float, bool, FloatArray]:
        """Best valid candidate: (q (A,), residual, converged, stage residuals (4,)).

        Among candidates within :data:`COST_TIE` of the lowest cost, the one nearest the
        reference wins, so symmetric branches are resolved the same way on every frame.
        When both arms are active, one more start is tried: each arm taken from the
        candidate that fitted that arm best. Candidate ``k`` pairs both arms' ``k``-th
        library entries, so without it a frame whose arms find their right branch in
        different candidates ends with one arm in a local minimum.
        """
        robot = objective.robot
        q_ref = robot.reference_commands[: robot.arm_dof]
        best: tuple[FloatArray, float, FloatArray, bool] | None = None
        best_key = (np.inf, np.inf)
        stages = plan_stages(objective, ft, self.config.bilateral)
        finals: list[FloatArray] = []

        def run(q0: FloatArray) -> None:
            nonlocal best, best_key
            q = q0.copy()
            per_stage = np.full(len(STAGE_NAMES), np.nan)
            converged = False
            for stage in stages:
                if stage.name == "palm":
                    q = library.best_distal(q, ft)
                q, converged = self.run_stage(objective, q, ft, stage)
                per_stage[STAGE_NAMES.index(stage.name)] = objective.cost(q, ft)
            valid = bool(
                np.all(np.isfinite(q))
                and np.all(q >= robot.arm_lower - LIMIT_SLACK_RAD)
                and np.all(q <= robot.arm_upper + LIMIT_SLACK_RAD)
            )
            if not valid:
                return
            finals.append(q)
            cost = objective.cost(q, ft)
            key = (cost, float(np.sum((q - q_ref) ** 2)))
            if (
                best is None
                or key[0] < best_key[0] - COST_TIE
                or (key[0] <= best_key[0] + COST_TIE and key[1] < best_key[1])
            ):
                best = (np.clip(q, robot.arm_lower, robot.arm_upper), cost, per_stage, converged)
                best_key = key

        for q0 in library.proximal_starts(ft, self.config.candidates):
            run(q0)
        if len(finals) > 1 and bool(np.all(ft.active)):
            mixed = q_ref.copy()
            for side in range(N_HANDS):
                one_side = ft._replace(active=np.arange(N_HANDS) == side)
                side_costs = [objective.cost(q, one_side) for q in finals]
                mask = objective.side_mask[side]
                mixed[mask] = finals[int(np.argmin(side_costs))][mask]
            if not any(np.array_equal(mixed, q) for q in finals):
                run(mixed)
        if best is None:
            raise SolverError(
                f"{type(self).__name__}: no initialization candidate gave a finite "
                "configuration inside the joint limits"
            )
        return best[0], best[1], best[3], best[2]

    def solve(self, targets: GeometricTargets, robot: RobotKinematics) -> IKResult:
        objective = FrameObjective(robot, self.config.weights)
        self.prepare(robot)
        if self.config.candidates < 1:
            raise ConfigError(f"solver.candidates must be >= 1, got {self.config.candidates}")
        if self.config.library_size < 1:
            raise ConfigError(f"solver.library_size must be >= 1, got {self.config.library_size}")
        library = StartLibrary(objective, self.config.library_size, self.config.seed)
        T = targets.frames
        q = np.empty((T, robot.arm_dof))
        residual = np.empty(T)
        converged = np.zeros(T, dtype=bool)
        stage_res = np.empty((T, len(STAGE_NAMES)))
        for t in progress(range(T), desc=f"ik {type(self).__name__}", unit="frame"):
            try:
                q[t], residual[t], converged[t], stage_res[t] = self.solve_frame(
                    objective, frame_targets(targets, t), library
                )
            except SolverError as exc:
                raise SolverError(f"sequence {targets.sequence!r}, frame {t}: {exc}") from exc
        return IKResult(q_arms=q, residual=residual, converged=converged, stage_residuals=stage_res)
