"""The solver's compiled kernels built in a forked helper process while the run starts."""

from __future__ import annotations

import logging
import multiprocessing
import os
import time
from collections.abc import Callable
from typing import Any

from retarget_framework.lifeline import Lifeline
from retarget_framework.robot import RobotKinematics
from retarget_framework.stages.ik_solver import IKSolver
from retarget_framework.threads import single_threaded

log = logging.getLogger(__name__)

WARM_UP_WAIT_S = 300.0  # longest wait for the warm-up helper before solving without it [s]


class BackgroundWarmUp:
    """:meth:`IKSolver.warm_up` in a forked helper process, started at the beginning of a
    run (:func:`start_warm_up`). The helper writes the compiled kernels to the cache and
    exits; it ends with its parent (:mod:`retarget_framework.lifeline`) and any failure in
    it is ignored (it is an optimisation: the solving compiles what it lacks itself)."""

    def __init__(self, process: Any) -> None:
        self.process = process

    def wait(self, timeout_s: float = WARM_UP_WAIT_S) -> None:
        """Before the first solve: let the helper finish (what it compiles, the solve
        would compile again otherwise); a helper past ``timeout_s`` is stopped."""
        start = time.perf_counter()
        self.process.join(min(timeout_s, 1.0))
        if self.process.is_alive():
            log.info(
                "the solver's compiled kernels are being built (the first run after an "
                "install, or after an upgrade, compiles them once; later runs load them)"
            )
            self.process.join(timeout_s)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join()
        waited = time.perf_counter() - start
        if waited > 1.0:
            log.info("waited %.0f s for the solver's kernels to compile", waited)


def _warm_up_in_helper(
    solver: IKSolver, robot: RobotKinematics, lifeline: Lifeline
) -> None:  # pragma: no cover - runs in the forked helper
    lifeline.attach()
    try:
        with single_threaded():
            solver.warm_up(robot)
    except BaseException:
        os._exit(1)
    os._exit(0)


def start_warm_up(
    solver: IKSolver, robot: Callable[[], RobotKinematics]
) -> BackgroundWarmUp | None:
    """Fork the warm-up helper for ``solver`` on the robot ``robot()`` returns, where the
    solver has a warm-up and forking is possible (else ``None``: the solving compiles what
    it needs when it needs it)."""
    own = getattr(type(solver), "warm_up", None)
    if own is None or own is IKSolver.warm_up:
        return None
    if multiprocessing.current_process().daemon or (
        "fork" not in multiprocessing.get_all_start_methods()
    ):
        return None
    kinematics = robot()
    context = multiprocessing.get_context("fork")
    lifeline = Lifeline.for_pool(context)
    process = context.Process(
        target=_warm_up_in_helper, args=(solver, kinematics, lifeline), daemon=True
    )
    process.start()
    return BackgroundWarmUp(process)
