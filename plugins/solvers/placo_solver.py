"""``placo``: the four IK stages as Placo task-space QPs (soft tasks, hard joint limits).

Every stage term of eq. (14) becomes one Placo task whose squared error, times its
weight, equals the shared :class:`~retarget_framework.objective.FrameObjective` term to
first order, so both solvers descend the same objective and their stationary points agree:

================  ==============================================  ========================
term              Placo task                                      weight
================  ==============================================  ========================
upper arm u       axis-align: ``u_local`` in the elbow frame → u*   λ_u
forearm f         axis-align: ``f_local`` in the wrist frame → f*   λ_f
bend b            axis-align: ``b_local`` in the elbow frame → b*   λ_b · w_b
flexion θ         relative orientation elbow → wrist frame:        λ_θ
                  the reference relative rotation turned about
                  the hinge axis ``u_local × b_local`` by θ* − θ_ref
palm R            orientation of the palm frame → R*               λ_R · w_palm
position          position of elbow / wrist → p* (baseline)        λ_p
bilateral r_x     wrist y about the current mid-point, both sides  2 λ_x w_bil / d²
bilateral r_y     wrist z about the current mid-point, both sides  2 λ_y w_bil / d²
regularization    joints task: free joints → the stage's start     λ_reg
================  ==============================================  ========================

Why these choices:

- The segment axes are constant in the frames the robot description names (the elbow
  frame rides on the upper arm, the wrist frame on the forearm). They are read once from
  forward kinematics at the reference pose and *checked* on random configurations in
  :meth:`PlacoSolver.prepare`; a robot whose frames break that assumption is rejected with
  the offending frame named, rather than solved wrongly.
- For a hinge elbow the bending direction b = unit(f − (u·f) u) is constant in the
  upper-arm frame, and the flexion θ is the hinge angle: an axis-align and a relative
  orientation task express them exactly (the orientation error has norm |θ − θ*|), with
  no 1/sin θ singularity near the straight arm.
- The bilateral relation is a function of the wrist difference only; each iteration the
  two wrists are given y/z targets symmetric about their current mid-point. With weight
  2 λ / d² the tasks' gradient equals the relation term's gradient at every iterate, so
  the fixed point is the objective's (the mid-point rows only damp the step).
- Joints not in ``stage.free`` are masked (exactly fixed); Placo's floating base and all
  non-arm joints (fingers and their mimics) are masked for good.

Each iteration is one Placo QP (``solve(True)``) — a Gauss-Newton step with Placo's
regularisation task as Levenberg-Marquardt damping. A step is kept only if the shared
stage objective decreases (else it is undone and the damping raised), so the stage stops
when that objective stops decreasing or the budget runs out.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from retarget_framework.errors import ConfigError, RobotDescriptionError
from retarget_framework.geometry import EPS_LENGTH
from retarget_framework.ik.config import SolverConfig
from retarget_framework.ik.frame_solver import FrameIKSolver
from retarget_framework.ik.schedule import Stage, stage_tolerance
from retarget_framework.objective import FrameObjective
from retarget_framework.objective_terms import FrameTargets, ObjectiveWeights
from retarget_framework.ranges import at_least, greater, ranges
from retarget_framework.robot import RobotKinematics
from retarget_framework.robot_check import KinematicsLibrary
from retarget_framework.types import LEFT, N_HANDS, RIGHT, SIDES, FloatArray

DAMPING_MIN, DAMPING_MAX = 1e-10, 1e4  # bounds of the step damping μ [cost / rad²]
DAMPING_INCREASE, DAMPING_DECREASE = 10.0, 10.0
STEP_TOLERANCE_RAD = 1e-10  # a step shorter than this ends the stage [rad]
ALIGNED_SIN = 1e-12  # Placo's axis-align frame is undefined for exactly (anti)parallel axes
ALIGN_NUDGE_RAD = 1e-8  # ... so the target is turned by this much, far below any tolerance
AXIS_CHECK_TOLERANCE = 1e-6  # segment axes must be this constant in their frames [unit]
AXIS_CHECK_SAMPLES = 16  # random configurations the constancy check uses
AXIS_CHECK_SEED = 12345


@ranges(
    max_iterations=at_least(1, "QP iterations per stage"),
    damping=greater(0.0, "initial LM damping [cost / rad²]"),
    dt=greater(0.0, "Placo's integration step [s]"),
)
@dataclass
class PlacoSolverConfig(SolverConfig):
    """``+solver=placo``: :class:`SolverConfig` plus Placo's own settings.

    Attributes:
        max_iterations: Placo QP iterations per stage (one QP is one Gauss-Newton step).
        damping: initial weight μ of Placo's regularisation task, the LM damping on the
            step Δq [cost / rad²]; adapted per iteration within [1e-10, 1e4].
        dt: duration of one QP step [s]; with ``velocity_limits`` each joint moves at most
            ``v_max · dt`` per iteration (a trust region from the URDF's velocity limits).
        velocity_limits: bound each step by the URDF velocity limits times ``dt``.
    """

    _target_: str = "retarget_plugins.solvers.placo_solver.PlacoSolver"
    weights: ObjectiveWeights = field(default_factory=ObjectiveWeights)
    max_iterations: int = 60
    damping: float = 1e-3
    dt: float = 0.05
    velocity_limits: bool = False


class _ArmTasks:
    """The per-side Placo tasks (built once) and the constant local axes they use."""

    def __init__(self, placo: Any, wrapper: Any, names: dict[str, str], axes: dict[str, Any]):
        frame = {role: wrapper.model.getFrameId(names[role]) for role in names}
        self.u_local: FloatArray = axes["u"]
        self.f_local: FloatArray = axes["f"]
        self.b_local: FloatArray = axes["b"]
        self.hinge_local: FloatArray = axes["hinge"]
        self.R_elbow_wrist_reference: FloatArray = axes["R_ew"]
        self.flexion_reference: float = axes["theta"]
        self.frames = names
        self.upper_arm = placo.AxisAlignTask(frame["elbow"], self.u_local, self.u_local)
        self.forearm = placo.AxisAlignTask(frame["wrist"], self.f_local, self.f_local)
        self.bend = placo.AxisAlignTask(frame["elbow"], self.b_local, self.b_local)
        self.flexion = placo.RelativeOrientationTask(
            frame["elbow"], frame["wrist"], self.R_elbow_wrist_reference
        )
        self.palm = placo.OrientationTask(frame["palm"], np.eye(3))
        self.elbow_position = placo.PositionTask(frame["elbow"], np.zeros(3))
        self.wrist_position = placo.PositionTask(frame["wrist"], np.zeros(3))
        self.lateral = placo.PositionTask(frame["wrist"], np.zeros(3))
        self.lateral.mask.set_axises("y")
        self.vertical = placo.PositionTask(frame["wrist"], np.zeros(3))
        self.vertical.mask.set_axises("z")


def _rotation_about(axis: FloatArray, angle: float) -> FloatArray:
    """Rodrigues' rotation (3, 3) about the unit ``axis`` by ``angle`` [rad]."""
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def _segment_axes(
    p_s: FloatArray, p_e: FloatArray, p_w: FloatArray, R_e: FloatArray, R_w: FloatArray
) -> dict[str, Any]:
    """Upper-arm, forearm and bend axes in their frames, the hinge axis and the flexion."""
    u = (p_e - p_s) / np.linalg.norm(p_e - p_s)
    f = (p_w - p_e) / np.linalg.norm(p_w - p_e)
    c = float(np.clip(u @ f, -1.0, 1.0))
    g = f - c * u
    b = g / max(float(np.linalg.norm(g)), EPS_LENGTH)
    u_local, b_local = R_e.T @ u, R_e.T @ b
    return {
        "u": u_local,
        "f": R_w.T @ f,
        "b": b_local,
        "hinge": np.cross(u_local, b_local),
        "R_ew": R_e.T @ R_w,
        "theta": float(np.arccos(c)),
    }


class PlacoSolver(FrameIKSolver):
    """Placo's weighted task-space QP, iterated per stage with LM damping and line checks.

    Attributes:
        config: the :class:`PlacoSolverConfig`.
    """

    config: PlacoSolverConfig

    def __init__(self, **config: object) -> None:
        config.pop("_target_", None)
        super().__init__(PlacoSolverConfig(), **config)
        if self.config.damping <= 0.0 or self.config.dt <= 0.0:
            raise ConfigError(
                f"solver.damping and solver.dt must be > 0, got {self.config.damping}, "
                f"{self.config.dt}"
            )
        self._robot: RobotKinematics | None = None

    # -- per-robot problem -----------------------------------------------------------------
    def prepare(self, robot: RobotKinematics) -> None:
        """Build the Placo robot, solver and every task once; later calls reuse them."""
        if self._robot is robot:
            return
        import pinocchio as pin
        import placo

        self._placo = placo
        wrapper = placo.RobotWrapper(
            str(robot.description.urdf_path), placo.Flags.ignore_collisions
        )
        solver = placo.KinematicsSolver(wrapper)
        solver.mask_fbase(True)
        solver.enable_joint_limits(True)
        solver.enable_velocity_limits(self.config.velocity_limits)
        solver.dt = self.config.dt
        arm_names = robot.command_names[: robot.arm_dof]
        placo_joints = [n for n in wrapper.model.names[1:] if n != "root_joint"]
        missing = [n for n in arm_names if n not in placo_joints]
        if missing:
            raise RobotDescriptionError(
                f"robot {robot.description.name!r}: Placo did not load arm joints {missing}"
            )
        for name in placo_joints:
            if name not in arm_names:
                solver.mask_dof(name)
        # Placo's configuration (floating base first): arms from the candidate, every other
        # joint at the reference (hands open, mimics applied, locks held).
        q_ref = wrapper.state.q.copy()
        for name in placo_joints:
            pin_q = robot.model.idx_qs[robot.model.getJointId(name)]
            q_ref[wrapper.get_joint_offset(name)] = robot.q_reference[pin_q]
        self._q_placo_reference = q_ref
        self._arm_offsets = np.array([wrapper.get_joint_offset(n) for n in arm_names])
        self._arm_names = arm_names

        data = robot.model.createData()
        pin.framesForwardKinematics(robot.model, data, robot.q_reference)
        self._arms: list[_ArmTasks] = []
        for side, arm in enumerate(robot.description.arms):
            names = {
                "shoulder": arm.shoulder_frame,
                "elbow": arm.elbow_frame,
                "wrist": arm.wrist_frame,
                "palm": arm.palm_frame,
            }
            axes = self._axes(robot, data, side)
            self._check_axes(robot, side, axes, names)
            self._arms.append(_ArmTasks(placo, wrapper, names, axes))
        self._joints = placo.JointsTask()
        self._damping = placo.RegularizationTask()
        self._damping.configure("damping", "soft", self.config.damping)
        solver.add_task(self._damping)
        self._joints_added = False
        self._active: list[Any] = []
        self._wrapper, self._solver = wrapper, solver
        self._robot = robot

    @staticmethod
    def _axes(robot: RobotKinematics, data: Any, side: int) -> dict[str, Any]:
        oMf = data.oMf
        ids = {role: robot.frame_ids[role][side] for role in ("shoulder", "elbow", "wrist")}
        return _segment_axes(
            np.asarray(oMf[ids["shoulder"]].translation),
            np.asarray(oMf[ids["elbow"]].translation),
            np.asarray(oMf[ids["wrist"]].translation),
            np.asarray(oMf[ids["elbow"]].rotation),
            np.asarray(oMf[ids["wrist"]].rotation),
        )

    def _check_axes(
        self, robot: RobotKinematics, side: int, axes: dict[str, Any], names: dict[str, str]
    ) -> None:
        """Reject robots whose segment axes move in their frames (the tasks would be wrong)."""
        import pinocchio as pin

        data = robot.model.createData()
        rng = np.random.default_rng(AXIS_CHECK_SEED)
        lo, hi = robot.arm_lower, robot.arm_upper
        for _ in range(AXIS_CHECK_SAMPLES):
            q_arms = rng.uniform(lo, hi)
            pin.framesForwardKinematics(robot.model, data, robot.configuration_from_arms(q_arms))
            now = self._axes(robot, data, side)
            predicted_R_ew = (
                _rotation_about(axes["hinge"], now["theta"] - axes["theta"]) @ axes["R_ew"]
            )
            checks = {
                f"upper-arm axis in frame {names['elbow']!r}": now["u"] - axes["u"],
                f"forearm axis in frame {names['wrist']!r}": now["f"] - axes["f"],
                f"bend axis in frame {names['elbow']!r}": (
                    now["b"] - axes["b"] if np.sin(now["theta"]) > 1e-3 else np.zeros(3)
                ),
                f"hinge rotation {names['elbow']!r} -> {names['wrist']!r}": (
                    now["R_ew"] - predicted_R_ew
                ),
            }
            for what, deviation in checks.items():
                if float(np.max(np.abs(deviation))) > AXIS_CHECK_TOLERANCE:
                    raise RobotDescriptionError(
                        f"robot {robot.description.name!r}, {SIDES[side]} arm: the placo solver "
                        f"needs a constant {what} (a hinge elbow, the elbow frame on the upper "
                        f"arm and the wrist frame on the forearm); it varies by "
                        f"{float(np.max(np.abs(deviation))):.2e} at q_arms={np.round(q_arms, 3)}"
                    )

    # -- one stage -------------------------------------------------------------------------
    def _set_tasks(self, tasks: list[tuple[Any, float]]) -> None:
        """Make exactly ``tasks`` (task, weight) the solver's soft tasks (plus damping)."""
        for task in self._active:
            self._solver.remove_task(task)
        self._active = []
        for task, weight in tasks:
            task.configure(f"task{len(self._active)}", "soft", float(weight))
            self._solver.add_task(task)
            self._active.append(task)

    def _stage_tasks(
        self, ft: FrameTargets, stage: Stage, anchor: FloatArray
    ) -> tuple[list[tuple[Any, float]], list[tuple[Any, str, FloatArray]]]:
        """The stage's (task, weight) pairs and its axis-align tasks (task, local axis, sin)."""
        w = self.config.weights
        terms = set(stage.terms)
        tasks: list[tuple[Any, float]] = []
        axis_tasks: list[tuple[Any, str, FloatArray]] = []

        def axis(
            task: Any, frame: str, local: FloatArray, target: FloatArray | None, weight: float
        ) -> None:
            if target is None or weight <= 0.0 or np.linalg.norm(target) < EPS_LENGTH:
                return
            task.targetAxis_world = np.asarray(target, dtype=np.float64)
            tasks.append((task, weight))
            axis_tasks.append((task, frame, local))

        for side in (LEFT, RIGHT):
            if not ft.active[side]:
                continue
            arm = self._arms[side]
            if "upper_arm" in terms and ft.upper_arm is not None:
                axis(
                    arm.upper_arm, arm.frames["elbow"], arm.u_local, ft.upper_arm[side], w.upper_arm
                )
            if "forearm" in terms and ft.forearm is not None:
                axis(arm.forearm, arm.frames["wrist"], arm.f_local, ft.forearm[side], w.forearm)
            if "bend" in terms and ft.bend_dir is not None and ft.bend_weight is not None:
                weight = w.bend * float(ft.bend_weight[side])
                axis(arm.bend, arm.frames["elbow"], arm.b_local, ft.bend_dir[side], weight)
            if "flexion" in terms and ft.flexion is not None and w.flexion > 0.0:
                turn = float(ft.flexion[side]) - arm.flexion_reference
                arm.flexion.R_a_b = _rotation_about(arm.hinge_local, turn) @ (
                    arm.R_elbow_wrist_reference
                )
                tasks.append((arm.flexion, w.flexion))
            if "position" in terms and w.position > 0.0:
                if ft.wrist_position is not None:
                    arm.wrist_position.target_world = np.asarray(ft.wrist_position[side])
                    tasks.append((arm.wrist_position, w.position))
                if ft.elbow_position is not None:
                    arm.elbow_position.target_world = np.asarray(ft.elbow_position[side])
                    tasks.append((arm.elbow_position, w.position))
            palm_weight = w.palm * float(ft.palm_weight[side])
            if "palm" in terms and palm_weight > 0.0:
                arm.palm.R_world_frame = np.asarray(ft.palm_rotation[side])
                tasks.append((arm.palm, palm_weight))
        if self._bilateral(ft, stage):
            d2 = self._robot_checked().shoulder_width ** 2
            for side in (LEFT, RIGHT):
                arm = self._arms[side]
                tasks.append((arm.lateral, 2.0 * w.bilateral_x * ft.bilateral_weight / d2))
                tasks.append((arm.vertical, 2.0 * w.bilateral_y * ft.bilateral_weight / d2))
        if w.regularization > 0.0:
            self._joints.set_joints(
                {n: float(a) for n, a in zip(self._arm_names, anchor, strict=True)}
            )
            tasks.append((self._joints, w.regularization))
        return tasks, axis_tasks

    @staticmethod
    def _bilateral(ft: FrameTargets, stage: Stage) -> bool:
        return (
            "bilateral" in stage.terms
            and ft.relation is not None
            and ft.bilateral_weight > 0.0
            and bool(np.all(ft.active[:N_HANDS]))
        )

    def _robot_checked(self) -> RobotKinematics:
        assert self._robot is not None, "prepare(robot) must run before run_stage"
        return self._robot

    def _retarget_iteration(
        self, ft: FrameTargets, stage: Stage, axis_tasks: list[tuple[Any, str, FloatArray]]
    ) -> None:
        """Per-iteration targets: wrist mid-point targets, and no exactly aligned axes."""
        wrapper = self._wrapper
        for task, frame, local in axis_tasks:
            R = wrapper.get_T_world_frame(frame)[:3, :3]
            current = R @ local
            target = np.asarray(task.targetAxis_world, dtype=np.float64)
            target = target / math.sqrt(float(target @ target))
            # |current × target|, in scalar float math: this runs once per task per QP.
            cx = current[1] * target[2] - current[2] * target[1]
            cy = current[2] * target[0] - current[0] * target[2]
            cz = current[0] * target[1] - current[1] * target[0]
            if math.sqrt(cx * cx + cy * cy + cz * cz) < ALIGNED_SIN:
                # Turn the target by a negligible angle about an axis orthogonal to it.
                other = np.eye(3)[int(np.argmin(np.abs(target)))]
                normal = np.cross(target, other)
                normal /= np.linalg.norm(normal)
                task.targetAxis_world = target + ALIGN_NUDGE_RAD * np.cross(normal, target)
        if self._bilateral(ft, stage):
            assert ft.relation is not None
            d = self._robot_checked().shoulder_width
            pL = wrapper.get_T_world_frame(self._arms[LEFT].frames["wrist"])[:3, 3]
            pR = wrapper.get_T_world_frame(self._arms[RIGHT].frames["wrist"])[:3, 3]
            mid = 0.5 * (pL + pR)
            sign = 1.0 if pR[1] - pL[1] >= 0.0 else -1.0
            half = 0.5 * np.array([0.0, sign * ft.relation[0] * d, ft.relation[1] * d])
            self._arms[LEFT].lateral.target_world = mid - half
            self._arms[LEFT].vertical.target_world = mid - half
            self._arms[RIGHT].lateral.target_world = mid + half
            self._arms[RIGHT].vertical.target_world = mid + half

    def _set_state(self, q_arms: FloatArray) -> None:
        q = self._q_placo_reference.copy()
        q[self._arm_offsets] = q_arms
        self._wrapper.state.q = q
        self._wrapper.update_kinematics()

    def run_stage(
        self, objective: FrameObjective, q: FloatArray, ft: FrameTargets, stage: Stage
    ) -> tuple[FloatArray, bool]:
        robot = self._robot_checked()
        lo, hi = robot.arm_lower, robot.arm_upper
        if not stage.free.any():
            return q, True
        solver = self._solver
        for name, free in zip(self._arm_names, stage.free, strict=True):
            if free:
                solver.unmask_dof(name)
            else:
                solver.mask_dof(name)
        q_start = q.copy()
        anchor = objective.q_anchor
        tasks, axis_tasks = self._stage_tasks(ft, stage, anchor)
        self._set_tasks(tasks)
        self._set_state(q)

        def stage_cost(q_arms: FloatArray) -> float:
            return objective.stage_cost(q_arms, ft, stage.terms, stage.free, anchor)

        cost = stage_cost(q)
        if not np.isfinite(cost):
            # Non-finite targets (a degenerate frame): placo's QP would raise on the NaN
            # tasks. Nothing to descend; the frame falls back to the reference, as with
            # every solver (FrameIKSolver.solve_frame).
            return q, False
        tolerance = stage_tolerance(self.config, stage.name)
        mu = self.config.damping
        converged = False
        for _ in range(self.config.max_iterations):
            self._retarget_iteration(ft, stage, axis_tasks)
            self._damping.configure("damping", "soft", mu)
            self._solver.solve(True)
            self._wrapper.update_kinematics()
            q_new = np.clip(self._wrapper.state.q[self._arm_offsets], lo, hi)
            cost_new = stage_cost(q_new)
            if cost_new < cost:
                decrease, moved = cost - cost_new, float(np.max(np.abs(q_new - q)))
                q, cost = q_new, cost_new
                mu = max(mu / DAMPING_DECREASE, DAMPING_MIN)
                if decrease < tolerance or moved < STEP_TOLERANCE_RAD:
                    converged = True
                    break
            else:
                self._set_state(q)
                if mu >= DAMPING_MAX:
                    converged = True  # no descent direction left: a (local) minimum
                    break
                mu = min(mu * DAMPING_INCREASE, DAMPING_MAX)
        q_out = np.clip(q, lo, hi)
        assert np.all(q_out >= lo) and np.all(q_out <= hi)
        assert np.all(q_out[~stage.free] == q_start[~stage.free]), "a fixed joint moved"
        return q_out, converged

    def __repr__(self) -> str:
        c = self.config
        return (
            f"PlacoSolver(candidates={c.candidates}, max_iterations={c.max_iterations}, "
            f"damping={c.damping}, dt={c.dt}, velocity_limits={c.velocity_limits}, "
            f"bilateral={c.bilateral}, weights={c.weights})"
        )


class PlacoLibrary(KinematicsLibrary):
    """Placo for ``retarget-plugins check``: the URDF as the placo solver loads it."""

    name = "Placo"

    def __init__(self, urdf: str) -> None:
        import placo

        self.robot = placo.RobotWrapper(urdf, placo.Flags.ignore_collisions)

    def poses(
        self, joint_values: Mapping[str, float], frames: Sequence[str]
    ) -> dict[str, FloatArray]:
        for name, value in joint_values.items():
            self.robot.set_joint(name, value)
        self.robot.update_kinematics()
        return {f: np.asarray(self.robot.get_T_world_frame(f)) for f in frames}
