"""Frame-independent solving in chunks over a pool of forked worker processes, and what
follows every frame-wise solve (the continuity selection, the wrist fade)."""

from __future__ import annotations

import dataclasses
import itertools
import multiprocessing
import os
import weakref
from abc import abstractmethod
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from retarget_framework.continuity import apply_continuity
from retarget_framework.errors import ConfigError
from retarget_framework.ik.config import SolverConfig, check_solver_config
from retarget_framework.lifeline import Lifeline
from retarget_framework.objective_terms import ObjectiveWeights
from retarget_framework.progress import progress, set_enabled
from retarget_framework.robot import RobotKinematics
from retarget_framework.robot_check import round_trip_targets
from retarget_framework.stages.ik_solver import IKSolver
from retarget_framework.threads import single_threaded
from retarget_framework.types import FloatArray, GeometricTargets, IKCandidates, IKResult
from retarget_framework.wrist_fade import fade_wrists, wrist_joints

_WORKER_STATE: tuple[ChunkedIKSolver, RobotKinematics] | None = None


def available_cores() -> int:
    """Cores this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def _init_worker(
    solver_ref: weakref.ReferenceType[ChunkedIKSolver], robot: RobotKinematics, lifeline: Lifeline
) -> None:
    """Pool initializer. The pool forks, so the worker's memory is a copy of the parent's
    (nothing is pickled): the solver, with the per-robot state built in
    :meth:`ChunkedIKSolver.setup`, is alive there. It is passed by weak reference so
    that the parent's pool does not keep its own solver alive (solver → pool → solver):
    dropping the solver shuts the workers down at once. The worker ends with its parent,
    however the parent ends (:mod:`retarget_framework.lifeline`)."""
    global _WORKER_STATE
    lifeline.attach()
    solver = solver_ref()
    assert solver is not None, "the forked copy of the solver is alive in the worker"
    set_enabled(False)
    threadpool_limits(limits=1)  # for the worker's lifetime (see solve)
    _WORKER_STATE = (solver, robot)


def _solve_chunk_in_worker(targets: GeometricTargets, start: int, stop: int) -> IKResult:
    """Pool task: frames ``start:stop`` of ``targets`` with the worker's solver."""
    assert _WORKER_STATE is not None, "the pool initializer sets the worker's solver"
    solver, robot = _WORKER_STATE
    return solver.solve_range(targets, robot, start, stop)


def _concatenate(parts: list[IKResult]) -> IKResult:
    stage = [p.stage_residuals for p in parts]
    return IKResult(
        q_arms=np.concatenate([p.q_arms for p in parts]),
        residual=np.concatenate([p.residual for p in parts]),
        converged=np.concatenate([p.converged for p in parts]),
        stage_residuals=(
            None if any(s is None for s in stage) else np.concatenate(stage)  # type: ignore[arg-type]
        ),
        fallback=np.concatenate(
            [
                p.fallback if p.fallback is not None else np.zeros(len(p.residual), bool)
                for p in parts
            ]
        ),
        candidates=concatenate_candidates([p.candidates for p in parts]),
    )


def concatenate_candidates(parts: list[IKCandidates | None]) -> IKCandidates | None:
    """The candidates of consecutive frame ranges as one (None if any range has none)."""
    if not parts or any(p is None for p in parts):
        return None
    kept = [p for p in parts if p is not None]
    return IKCandidates(
        q_arms=np.concatenate([p.q_arms for p in kept]),
        residual=np.concatenate([p.residual for p in kept]),
        converged=np.concatenate([p.converged for p in kept]),
        stage_residuals=np.concatenate([p.stage_residuals for p in kept]),
    )


class ChunkedIKSolver(IKSolver):
    """Frame-independent solver: any split of the frames gives the same result, so a long
    sequence is cut into contiguous chunks solved by a pool of forked processes.

    A subclass implements :meth:`solve_range`; the pool, the ``solver.workers`` option and
    the shared config checks (:func:`~retarget_framework.ik.config.check_solver_config`)
    live here.

    Attributes:
        config: the :class:`SolverConfig` (or a subclass).
        min_frames_per_worker: frames a worker must get before a second process pays for
            handing it work (pickling the targets and the result) under ``workers=0``.
            The pool is forked once and kept for the following sequences of the same
            robot and settings, so its start-up is paid once per run, not per sequence.
        chunks_per_worker: frame chunks handed to each process; more chunks balance
            frames of unequal cost, fewer keep a vectorised solver's batches large.
    """

    min_frames_per_worker = 16
    chunks_per_worker = 4

    def __init__(self, config: SolverConfig | None = None, **overrides: object) -> None:
        self._pool: ProcessPoolExecutor | None = None
        self._pool_key: tuple[object, ...] | None = None
        self.config = config if config is not None else SolverConfig()
        for key, value in overrides.items():
            if not hasattr(self.config, key):
                raise ConfigError(f"unknown solver option {key!r}")
            if key == "weights" and not isinstance(value, ObjectiveWeights):
                value = ObjectiveWeights(**dict(value))  # type: ignore[call-overload]
            setattr(self.config, key, value)
        self.check_config()

    def check_config(self) -> None:
        check_solver_config(self.config)

    @property
    def pool(self) -> ProcessPoolExecutor | None:
        """The worker processes of the last parallel solve, kept for the next sequence of
        the same robot and settings; ``None`` before one, after :meth:`close`, in a copy."""
        return self._pool

    @abstractmethod
    def solve_range(
        self, targets: GeometricTargets, robot: RobotKinematics, start: int, stop: int
    ) -> IKResult:
        """The result of frames ``start:stop`` (each frame solved on its own)."""

    def prepare(self, robot: RobotKinematics) -> None:
        """Build per-robot state once per sequence (e.g. a Placo solver)."""

    def setup(self, robot: RobotKinematics) -> None:
        """Everything :meth:`solve_range` needs, built before the pool forks (shared)."""
        self.prepare(robot)

    def workers_for(self, frames: int) -> int:
        """Processes for a sequence of ``frames`` frames (``solver.workers``, 0 = auto)."""
        if multiprocessing.current_process().daemon or (
            "fork" not in multiprocessing.get_all_start_methods()
        ):
            return 1  # daemonic workers cannot fork; without fork state is not inherited
        if self.config.workers > 0:
            return max(1, min(self.config.workers, frames))
        return max(1, min(available_cores(), frames // self.min_frames_per_worker))

    def solve(self, targets: GeometricTargets, robot: RobotKinematics) -> IKResult:
        # Tiny A×A systems: library threads only add synchronisation (measured in
        # benchmarks/run.py); the cores go to the workers (retarget_framework.threads).
        # Entered here too, for solvers used outside the engine.
        with single_threaded():
            return self._solve(targets, robot)

    def _solve(self, targets: GeometricTargets, robot: RobotKinematics) -> IKResult:
        result = self._solve_frames(targets, robot)
        if self.config.continuity == "viterbi":

            def refine(frames: np.ndarray, starts: FloatArray) -> tuple[Any, Any, Any]:
                return self.refine(targets, robot, frames, starts)

            c = self.config
            result = apply_continuity(result, c.continuity_weight, c.continuity_tolerance, refine)
        if self.config.wrist_fade_frames > 0:
            seen = np.asarray(targets.active, dtype=bool)
            if targets.palm_weight is not None:
                seen = seen & (np.nan_to_num(targets.palm_weight) > 0.0)
            q = fade_wrists(result.q_arms, seen, wrist_joints(robot), self.config.wrist_fade_frames)
            result = dataclasses.replace(result, q_arms=q)
        return result

    @abstractmethod
    def refine(
        self,
        targets: GeometricTargets,
        robot: RobotKinematics,
        frames: np.ndarray,
        starts: FloatArray,
    ) -> tuple[FloatArray, FloatArray, np.ndarray]:
        """The schedule's last stage (every active joint, the full objective) on frames
        ``frames`` (N,) from ``starts`` (N, A): (q (N, A) within the limits, residual
        (N,) [cost], NaN where the result is not valid, converged (N,))."""

    def _solve_frames(self, targets: GeometricTargets, robot: RobotKinematics) -> IKResult:
        """Every frame solved on its own (in chunks over the worker pool)."""
        self.check_config()
        self.setup(robot)
        T = targets.frames
        workers = self.workers_for(T)
        if workers <= 1:
            return self.solve_range(targets, robot, 0, T)
        edges = np.linspace(0, T, min(T, workers * self.chunks_per_worker) + 1).round().astype(int)
        bounds = [(int(a), int(b)) for a, b in itertools.pairwise(edges) if b > a]
        if not self._pool_ready(robot, workers):
            # One frame in this process first: its compiled kernels (numba compiles on
            # first use) are then inherited by every forked worker, instead of each worker
            # compiling them again at once (benchmarks/cold_start.py measures the cost).
            self.solve_range(targets, robot, 0, 1)
        pool = self._pool_for(robot, workers)
        futures = [pool.submit(_solve_chunk_in_worker, targets, a, b) for a, b in bounds]
        try:
            parts = [
                f.result()
                for f in progress(
                    futures,
                    desc=f"ik {type(self).__name__} ({workers} workers)",
                    unit="chunk",
                    total=len(bounds),
                )
            ]
        except BaseException:
            # A failed or interrupted pool is not reused, and its workers stop now rather
            # than after the chunks they hold (Ctrl-C, SIGTERM: see ChunkedIKSolver.close).
            self.close(at_once=True)
            raise
        return _concatenate(parts)

    def warm_up(self, robot: RobotKinematics) -> None:
        """One round-trip frame (the robot's own forward kinematics as targets) through
        :meth:`solve_range` and the continuity's :meth:`refine`: every kernel either uses."""
        q, targets = round_trip_targets(robot, 1, 0)
        self.check_config()
        self.setup(robot)
        self.solve_range(targets, robot, 0, 1)
        if self.config.continuity == "viterbi":
            self.refine(targets, robot, np.zeros(1, dtype=np.int64), q)

    def _pool_key_for(self, robot: RobotKinematics, workers: int) -> tuple[int, int, str]:
        return (id(robot), workers, repr(self.config))

    def _pool_ready(self, robot: RobotKinematics, workers: int) -> bool:
        """Whether :meth:`_pool_for` would reuse the current pool (no fork)."""
        return self._pool is not None and self._pool_key == self._pool_key_for(robot, workers)

    def _pool_for(self, robot: RobotKinematics, workers: int) -> ProcessPoolExecutor:
        """The worker pool for ``robot`` and the current settings, forked on first use.

        Forking copies the solver after :meth:`setup`, so workers start with the robot
        model, objective and start library already built. A change of robot, settings or
        worker count replaces the pool (the old workers hold the old state).
        """
        key = self._pool_key_for(robot, workers)
        if self._pool is not None and self._pool_key == key:
            return self._pool
        self.close()
        context = multiprocessing.get_context("fork")
        # Made here, in the thread whose first submit forks the workers (ProcessPoolExecutor
        # forks them all then, from the submitting thread, under the fork start method).
        lifeline = Lifeline.for_pool(context)
        pool = ProcessPoolExecutor(
            workers,
            mp_context=context,
            initializer=_init_worker,
            initargs=(weakref.ref(self), robot, lifeline),
        )
        self._pool, self._pool_key, self._pool_lifeline = pool, key, lifeline
        self._pool_finalizer = weakref.finalize(self, pool.shutdown, wait=False)
        return pool

    def close(self, *, at_once: bool = False) -> None:
        """Stop the worker pool, if any (also done when the solver is garbage-collected
        and at interpreter exit). ``at_once``: end the workers now, abandoning the chunks
        they hold, instead of letting them finish their queued work first; the pool is
        joined either way, so no worker outlives the call."""
        pool, self._pool, self._pool_key = self._pool, None, None
        if pool is not None:
            self._pool_finalizer.detach()
            if at_once:
                self._pool_lifeline.stop.set()
            pool.shutdown(wait=True, cancel_futures=True)

    def __getstate__(self) -> dict[str, Any]:
        # Copies (deepcopy, pickling to a launcher) get no pool: processes do not copy.
        state = self.__dict__.copy()
        state.pop("_pool_finalizer", None)
        state.pop("_pool_lifeline", None)
        state["_pool"] = state["_pool_key"] = None
        return state
