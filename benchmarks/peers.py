"""This product's IK solvers against a GMR-style peer on ``mink`` (a measurement, not a test).

GMR (General Motion Retargeting, the field's most used retargeter) runs differential IK
on a MuJoCo model with mink: per frame, one pass per IK match table, each pass
``mink.solve_ik(configuration, tasks, dt, "daqp", damping=0.5)`` then
``configuration.integrate_inplace(v, dt)`` with ``dt = model.opt.timestep``, repeated at
most :data:`MAX_EXTRA_ITERATIONS` more times while the norm of the tasks' stacked errors
falls by more than :data:`STOP_DECREASE`; the configuration carries over from frame to
frame (warm start). Its tasks are ``mink.FrameTask(..., lm_damping=1)`` on robot bodies,
with targets mapped from the human. :class:`GmrStyleIK` is that loop on the arms:

- pass 1 (GMR's ``ik_match_table1``: orientations only on the arm bodies, cost 10): the
  palm orientation (the elbow and wrist bodies have position cost 0 there and no
  orientation target here, so they are not tasks);
- pass 2 (``ik_match_table2``: position 10, orientation 5): the elbow and wrist positions
  and the palm orientation.

The robot model is the one the ``mujoco_playback`` validator plays back in
(:func:`retarget_plugins.validators.playback.playback_model`: the URDF read by MuJoCo,
hands included, as GMR takes a robot's whole model). GMR's call,
``mink.solve_ik(configuration, tasks, dt, solver, damping, ik_limits)``, passes its limits
list as the sixth positional argument, which mink 1.3 reads as ``safety_break``: mink then
builds its default ``ConfigurationLimit`` (the one GMR's list holds) anew in every call.
Two arms run GMR's targets: ``gmr`` makes that call verbatim, ``gmr_lean`` passes the limit
built once as ``limits=`` with ``safety_break=True`` (the same steps, the JSON checks the
joint angles are equal, without the rebuild per call).

Two target sets on the same motion (the demo's 16 sequences, reconstructed and repaired as
a run does):

- ``gmr``: GMR's mapping, the human elbow and wrist positions scaled to the robot's arm
  length from the shoulder (this product's ``targets=absolute_position``, its
  position-transfer baseline), and the palm rotation;
- ``mink_dirs`` (with the lean call below): this product's own targets
  (``targets=relative_geometry``) turned into frame targets: elbow = robot shoulder +
  upper-arm direction × robot upper-arm length, wrist = elbow + forearm direction × robot
  forearm length, the palm rotation.

An arm the targets leave inactive (or a frame whose targets are not finite) aims at the
robot's reference pose, which the product's solvers hold. Every solver of this product
(``solver.workers=1``: all its CPU time is in this process) solves the relative-geometry
targets. The arms alternate (A B C ... A B C ...) for ``--repeats`` timed rounds after one
untimed warm-up round on one sequence, so a drift of the shared machine's speed hits all.

Reported per arm: frames per CPU-second (``time.process_time`` of the solve calls; median
over rounds and the range), the direction errors of ``retarget_framework.api.score``
against the relative-geometry targets (means, frame-weighted over sequences), joint-limit
violations (``metrics_temporal.validation_basic``), velocity violations
(``metrics_temporal.validation_limits`` at the sequence's frame rate), and the largest
joint step between frames::

    python benchmarks/peers.py --out benchmarks/results/peers.json
    python benchmarks/peers.py --quick        # 2 sequences, one round
"""

from __future__ import annotations

import argparse
import functools
import json
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from retarget_framework.threads import no_blas_thread_pool

no_blas_thread_pool()  # what the `retarget` command does, before numpy loads

import mink  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from machine import machine_info  # noqa: E402  (benchmarks/, the script's folder)

from retarget_framework import metrics_temporal  # noqa: E402
from retarget_framework.api import Retargeter, build_stage, compose, score  # noqa: E402
from retarget_framework.robot import RobotKinematics  # noqa: E402
from retarget_framework.types import FloatArray, GeometricTargets, HumanMotion  # noqa: E402
from retarget_plugins.validators.playback import playback_model  # noqa: E402

ROBOT = "haier_s01"
SOLVERS = ("batched", "pinocchio", "placo")
PEERS = {"gmr": ("gmr", True), "gmr_lean": ("gmr", False), "mink_dirs": ("mink_dirs", False)}
"""Each peer arm: its targets (a :class:`Workload` field) and whether it makes GMR's verbatim
call."""
QUICK_SEQUENCES = ("person", "grasp_right_mid")

QP_SOLVER = "daqp"  # GMR's default
DAMPING = 0.5  # GMR's Levenberg-Marquardt damping of solve_ik
TASK_LM_DAMPING = 1.0  # GMR's FrameTask lm_damping
MAX_EXTRA_ITERATIONS = 10  # GMR's max_iter: steps after the first, per pass
STOP_DECREASE = 1e-3  # GMR: iterate while the error norm falls by more than this
# (position cost, orientation cost) of GMR's arm bodies in its two tables (smplx_to_g1)
PASS_COSTS = ({"position": 0.0, "orientation": 10.0}, {"position": 10.0, "orientation": 5.0})
ERROR_KEYS = (
    "retarget.upper_arm_deg_mean",
    "retarget.forearm_deg_mean",
    "retarget.palm_deg_mean",
    "retarget.elbow_bend_dir_deg_mean",
)


@dataclass(frozen=True)
class FrameTargets:
    """Per-frame, per-side frame targets of the peer, robot base frame."""

    elbow: FloatArray  # (T, H, 3) [m]
    wrist: FloatArray  # (T, H, 3) [m]
    palm_rotation: FloatArray  # (T, H, 3, 3)


class GmrStyleIK:
    """GMR's differential-IK loop (module docstring) on a robot's arms.

    Args:
        robot: the robot's kinematics.
        verbatim_call: make GMR's call as written (the limit rebuilt in every call) rather
            than pass the limit built once.

    Attributes:
        configuration: the mink configuration, carried from frame to frame.
        iterations: solve_ik calls since construction.
    """

    def __init__(self, robot: RobotKinematics, verbatim_call: bool = False) -> None:
        self.robot = robot
        self.verbatim_call = verbatim_call
        pm = playback_model(robot)
        self.model: Any = pm.model  # mujoco.MjModel
        self._qpos_index = pm.qpos_index
        self._pin_q_index = pm.pin_q_index
        pin_to_qpos = dict(zip(pm.pin_q_index.tolist(), pm.qpos_index.tolist(), strict=True))
        self._arm_qpos = np.array([pin_to_qpos[int(i)] for i in robot.arm_q_index])
        self.configuration = mink.Configuration(self.model)
        self.limits = [mink.ConfigurationLimit(self.model)]
        self.dt = float(self.model.opt.timestep)  # [s] GMR's integration step
        descr = robot.description
        self._tasks: list[list[tuple[str, int, mink.FrameTask]]] = []
        for costs in PASS_COSTS:
            tasks = []
            for side, arm in enumerate(descr.arms):
                for role, frame in (("elbow", arm.elbow_frame), ("wrist", arm.wrist_frame)):
                    if costs["position"]:
                        tasks.append((role, side, self._task(frame, costs["position"], 0.0)))
                tasks.append(("palm", side, self._task(arm.palm_frame, 0.0, costs["orientation"])))
            self._tasks.append(tasks)
        self.reset()
        data = self.configuration.data
        # The palm origin from the wrist's, in the palm frame: fixed, as the wrist joints
        # turn about the wrist frame's origin; gives the palm task a position target
        # consistent with the wrist's (GMR's error norm counts every task's 6 rows).
        self._palm_offset_palm = np.array(
            [
                data.body(arm.palm_frame).xmat.reshape(3, 3).T
                @ (data.body(arm.palm_frame).xpos - data.body(arm.wrist_frame).xpos)
                for arm in descr.arms
            ]
        )  # (H, 3) [m]
        self.iterations = 0

    def _task(self, frame: str, position_cost: float, orientation_cost: float) -> mink.FrameTask:
        return mink.FrameTask(
            frame_name=frame,
            frame_type="body",
            position_cost=position_cost,
            orientation_cost=orientation_cost,
            lm_damping=TASK_LM_DAMPING,
        )

    def reset(self) -> None:
        """Start from the robot's reference pose (the first frame of a sequence)."""
        q = self.configuration.q.copy()
        q[self._qpos_index] = self.robot.q_reference[self._pin_q_index]
        self.configuration.update(q)

    @property
    def q_arms(self) -> FloatArray:
        """(A,) the configuration's arm joints [rad], in the robot's command order."""
        return np.asarray(self.configuration.q[self._arm_qpos], dtype=np.float64)

    def _error(self, tasks: list[mink.FrameTask]) -> float:
        return float(
            np.linalg.norm(np.concatenate([t.compute_error(self.configuration) for t in tasks]))
        )

    def _step(self, tasks: list[mink.FrameTask]) -> None:
        if self.verbatim_call:
            # GMR's call as written: mink 1.3 takes the sixth argument as safety_break
            v = mink.solve_ik(
                self.configuration,
                tasks,
                self.dt,
                QP_SOLVER,
                DAMPING,
                self.limits,  # type: ignore[arg-type]
            )
        else:
            v = self._lean_solve(tasks)
        self.configuration.integrate_inplace(v, self.dt)
        self.iterations += 1

    def _lean_solve(self, tasks: list[mink.FrameTask]) -> FloatArray:
        return mink.solve_ik(
            self.configuration,
            tasks,
            self.dt,
            QP_SOLVER,
            DAMPING,
            safety_break=True,
            limits=self.limits,
        )

    def set_targets(self, elbow: FloatArray, wrist: FloatArray, palm_rotation: FloatArray) -> None:
        """One frame's targets: elbow, wrist (H, 3) [m], palm rotations (H, 3, 3)."""
        for tasks in self._tasks:
            for role, side, task in tasks:
                if role == "palm":
                    R = palm_rotation[side]
                    p = wrist[side] + R @ self._palm_offset_palm[side]
                else:
                    R = np.eye(3)
                    p = (elbow if role == "elbow" else wrist)[side]
                task.set_target(mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(R), p))

    def solve_frame(self) -> None:
        """GMR's two passes from the current configuration, with its stop rule."""
        for pass_tasks in self._tasks:
            tasks = [task for _, _, task in pass_tasks]
            error = self._error(tasks)
            self._step(tasks)
            next_error = self._error(tasks)
            extra = 0
            while error - next_error > STOP_DECREASE and extra < MAX_EXTRA_ITERATIONS:
                error = next_error
                self._step(tasks)
                next_error = self._error(tasks)
                extra += 1

    def solve(self, targets: FrameTargets) -> FloatArray:
        """(T, A) arm joints [rad] of a sequence, warm-started frame to frame."""
        self.reset()
        T = targets.elbow.shape[0]
        q = np.empty((T, self.robot.arm_dof))
        for t in range(T):
            self.set_targets(targets.elbow[t], targets.wrist[t], targets.palm_rotation[t])
            self.solve_frame()
            q[t] = self.q_arms
        return q


def _held_at_reference(
    robot: RobotKinematics, active: np.ndarray, targets: FrameTargets
) -> FrameTargets:
    """Inactive sides and non-finite targets aim at the reference pose."""
    ref = robot.reference_features
    finite = (
        np.isfinite(targets.elbow).all(-1)
        & np.isfinite(targets.wrist).all(-1)
        & np.isfinite(targets.palm_rotation).all((-2, -1))
    )
    use = (np.asarray(active, dtype=bool) & finite)[..., None]  # (T, H, 1)
    return FrameTargets(
        elbow=np.where(use, targets.elbow, ref.elbow[None]),
        wrist=np.where(use, targets.wrist, ref.wrist[None]),
        palm_rotation=np.where(use[..., None], targets.palm_rotation, ref.palm_rotation[None]),
    )


def gmr_targets(absolute: GeometricTargets, robot: RobotKinematics) -> FrameTargets:
    """GMR's mapping: scaled positions (``targets=absolute_position``) and the palm."""
    assert absolute.elbow_position_robot is not None
    assert absolute.wrist_position_robot is not None
    return _held_at_reference(
        robot,
        absolute.active,
        FrameTargets(
            absolute.elbow_position_robot,
            absolute.wrist_position_robot,
            absolute.palm_rotation_robot,
        ),
    )


def direction_targets(relative: GeometricTargets, robot: RobotKinematics) -> FrameTargets:
    """This product's direction targets as frame targets on the robot's own link lengths."""
    assert relative.upper_arm_dir_robot is not None and relative.forearm_dir_robot is not None
    ref = robot.reference_features
    upper = np.linalg.norm(ref.elbow - ref.shoulder, axis=-1)[None, :, None]  # (1, H, 1) [m]
    fore = np.linalg.norm(ref.wrist - ref.elbow, axis=-1)[None, :, None]
    elbow = ref.shoulder[None] + relative.upper_arm_dir_robot * upper
    wrist = elbow + relative.forearm_dir_robot * fore
    return _held_at_reference(
        robot, relative.active, FrameTargets(elbow, wrist, relative.palm_rotation_robot)
    )


@dataclass
class Workload:
    """One sequence: the motion and both target sets."""

    motion: HumanMotion
    relative: GeometricTargets
    gmr: FrameTargets
    mink_dirs: FrameTargets


def load_workloads(sequences: tuple[str, ...] | None) -> tuple[list[Workload], RobotKinematics]:
    """The demo's motions and targets (every sequence of ``observer.sequence=all``)."""
    overrides = [f"+robot={ROBOT}", "+solver=batched", "observer.sequence=all", "progress=false"]
    with Retargeter(overrides) as rt:
        robot = rt.robot
        absolute_extractor = build_stage(
            compose([*overrides, "targets=absolute_position"]).targets, "targets"
        )
        workloads = []
        for name in sequences or rt.sequences():
            motion = rt.reconstruct(rt.observe(name))
            relative = rt.targets(motion)
            absolute = absolute_extractor.extract(motion, robot)
            workloads.append(
                Workload(
                    motion,
                    relative,
                    gmr_targets(absolute, robot),
                    direction_targets(relative, robot),
                )
            )
    return workloads, robot


def outcome(
    q_arms: list[FloatArray], workloads: list[Workload], robot: RobotKinematics
) -> dict[str, float]:
    """Direction errors (frame-weighted means), violations and the largest joint step."""
    frames = np.array([w.relative.frames for w in workloads], dtype=np.float64)
    out: dict[str, float] = {}
    per_sequence = [
        score(q, w.relative, w.motion, robot) for q, w in zip(q_arms, workloads, strict=True)
    ]
    for key in ERROR_KEYS:
        values = np.array([m.get(key, np.nan) for m in per_sequence])
        ok = np.isfinite(values)
        out[key] = float(np.average(values[ok], weights=frames[ok])) if ok.any() else np.nan
    limit_violations = velocity_violations = 0
    max_step = 0.0
    for q, w in zip(q_arms, workloads, strict=True):
        commands = np.tile(robot.reference_commands, (q.shape[0], 1))
        commands[:, : robot.arm_dof] = q
        basic = metrics_temporal.validation_basic(commands, robot.lower, robot.upper)
        t = np.arange(q.shape[0]) / w.relative.fps  # [s]
        limits, _ = metrics_temporal.validation_limits(
            commands, t, robot.velocity_limit, robot.acceleration_limit
        )
        limit_violations += int(basic["validation.joint_limit_violations"])
        velocity_violations += int(limits["validation.velocity_violations"])
        if q.shape[0] > 1:
            max_step = max(max_step, float(np.abs(np.diff(q, axis=0)).max()))
    out["validation.joint_limit_violations"] = limit_violations
    out["validation.velocity_violations"] = velocity_violations
    out["max_joint_step_deg"] = float(np.degrees(max_step))
    return out


def arms(
    robot: RobotKinematics, solvers: tuple[str, ...]
) -> tuple[dict[str, Callable[[Workload], FloatArray]], list[Retargeter], dict[str, GmrStyleIK]]:
    """Each arm as a function of one sequence's workload to its (T, A) arm joints; the
    product's pipelines (to close) and the peers' solvers."""
    table: dict[str, Callable[[Workload], FloatArray]] = {}
    opened = []
    peers = {}
    for name in solvers:
        rt = Retargeter(
            [f"+robot={ROBOT}", f"+solver={name}", "solver.workers=1", "progress=false"]
        )
        opened.append(rt)
        table[name] = functools.partial(_product_solve, rt)
    for peer, (field, verbatim) in PEERS.items():
        ik = peers[peer] = GmrStyleIK(robot, verbatim_call=verbatim)
        table[peer] = functools.partial(_peer_solve, ik, field)
    return table, opened, peers


def _product_solve(rt: Retargeter, w: Workload) -> FloatArray:
    return rt.solve(w.relative).q_arms


def _peer_solve(ik: GmrStyleIK, field: str, w: Workload) -> FloatArray:
    return ik.solve(getattr(w, field))


def measure(
    workloads: list[Workload], robot: RobotKinematics, solvers: tuple[str, ...], repeats: int
) -> dict[str, Any]:
    table, opened, peers = arms(robot, solvers)
    frames = sum(w.relative.frames for w in workloads)
    cpu: dict[str, list[float]] = {name: [] for name in table}
    wall: dict[str, list[float]] = {name: [] for name in table}
    solutions: dict[str, list[FloatArray]] = {}
    steps: dict[str, int] = {}  # a peer's solve_ik calls over the workload
    try:
        for solve in table.values():
            solve(workloads[0])  # warm-up: kernels, models, pools
        for _ in range(repeats):
            for name, solve in table.items():
                c0, w0 = time.process_time(), time.perf_counter()
                steps0 = peers[name].iterations if name in peers else 0
                solutions[name] = [solve(w) for w in workloads]
                cpu[name].append(time.process_time() - c0)
                wall[name].append(time.perf_counter() - w0)
                if name in peers:  # the same in every round: the loop is deterministic
                    steps[name] = peers[name].iterations - steps0
    finally:
        for rt in opened:
            rt.close()
    peer_cpu = statistics.median(cpu["gmr"])
    lean_cpu = statistics.median(cpu["gmr_lean"])
    results = {}
    for name in table:
        median = statistics.median(cpu[name])
        results[name] = {
            "frames_per_cpu_s": frames / median,
            "frames_per_cpu_s_range": [frames / max(cpu[name]), frames / min(cpu[name])],
            "cpu_s": cpu[name],
            "wall_s": wall[name],
            "speed_vs_gmr": peer_cpu / median,
            "speed_vs_gmr_lean": lean_cpu / median,
            **({"solve_ik_calls_per_frame": steps[name] / frames} if name in steps else {}),
            **outcome(solutions[name], workloads, robot),
        }
    same_steps = all(
        np.array_equal(a, b) for a, b in zip(solutions["gmr"], solutions["gmr_lean"], strict=True)
    )
    return {
        "frames": frames,
        "sequences": len(workloads),
        "gmr_lean_joint_angles_equal_gmr": same_steps,
        "arms": results,
    }


def markdown(report: dict[str, Any]) -> str:
    header = (
        "| solver | frames/CPU-s | × gmr | × gmr_lean | upper arm [°] | forearm [°] | "
        "bend [°] | palm [°] | limit viol. | velocity viol. | max step [°] |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|"
    )
    rows = [header]
    for name, r in report["arms"].items():
        lo, hi = r["frames_per_cpu_s_range"]
        rows.append(
            f"| {name} | {r['frames_per_cpu_s']:,.0f} ({lo:,.0f}–{hi:,.0f}) | "
            f"{r['speed_vs_gmr']:.2f} | {r['speed_vs_gmr_lean']:.2f} | "
            f"{r['retarget.upper_arm_deg_mean']:.2f} | {r['retarget.forearm_deg_mean']:.2f} | "
            f"{r['retarget.elbow_bend_dir_deg_mean']:.2f} | {r['retarget.palm_deg_mean']:.3f} | "
            f"{r['validation.joint_limit_violations']} | "
            f"{r['validation.velocity_violations']} | {r['max_joint_step_deg']:.1f} |"
        )
    return "\n".join(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="write the results as JSON (and .md beside)")
    parser.add_argument("--repeats", type=int, default=3, help="timed rounds of every arm")
    parser.add_argument("--solvers", default=",".join(SOLVERS), help="this product's solvers")
    parser.add_argument("--quick", action="store_true", help="2 sequences, one round")
    args = parser.parse_args()
    started = machine_info()
    workloads, robot = load_workloads(QUICK_SEQUENCES if args.quick else None)
    solvers = tuple(s for s in args.solvers.split(",") if s)
    report = measure(workloads, robot, solvers, 1 if args.quick else args.repeats)
    report["machine"] = started
    report["load_average_at_end"] = machine_info()["load_average"]
    report["mink"] = mink.__version__ if hasattr(mink, "__version__") else "unknown"
    report["mujoco"] = mujoco.__version__
    table = markdown(report)
    print(f"{report['frames']} frames, {report['sequences']} sequences")
    print(table)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=2, default=float) + "\n")
        args.out.with_suffix(".md").write_text(table + "\n")


if __name__ == "__main__":
    main()
