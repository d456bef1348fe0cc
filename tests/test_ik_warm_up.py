"""The solver's warm-up helper (retarget_framework/ik/warm_up.py): forked only for a solver
that has a warm-up, waited for before the first solve, stopped when it takes too long."""

from __future__ import annotations

import multiprocessing

import pytest

from retarget_framework.ik.warm_up import BackgroundWarmUp, start_warm_up
from retarget_framework.stages import IKSolver
from retarget_plugins.solvers.pinocchio_solver import PinocchioSolver


class NoWarmUp(IKSolver):
    def solve(self, targets, robot):  # type: ignore[no-untyped-def]
        raise AssertionError("not called")


def test_a_solver_without_a_warm_up_gets_no_helper_and_builds_no_robot() -> None:
    def robot() -> None:
        raise AssertionError("the robot is built only for a helper")

    assert start_warm_up(NoWarmUp(), robot) is None  # type: ignore[arg-type]


@pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(), reason="forks")
def test_the_helper_warms_the_solver_up_and_exits(haier) -> None:
    helper = start_warm_up(PinocchioSolver(candidates=2, library_size=64), lambda: haier)
    assert isinstance(helper, BackgroundWarmUp)
    helper.wait()
    assert not helper.process.is_alive()
    assert helper.process.exitcode == 0, "the warm-up raised in the helper"


class Stuck:
    """A helper process that never ends by itself."""

    def __init__(self) -> None:
        self.joins: list[float | None] = []
        self.terminated = False

    def join(self, timeout: float | None = None) -> None:
        self.joins.append(timeout)

    def is_alive(self) -> bool:
        return not self.terminated

    def terminate(self) -> None:
        self.terminated = True


def test_a_helper_past_the_timeout_is_stopped() -> None:
    stuck = Stuck()
    BackgroundWarmUp(stuck).wait(timeout_s=0.25)
    assert stuck.terminated
    assert max(t for t in stuck.joins if t is not None) <= 0.25
    assert stuck.joins[-1] is None  # reaped after the terminate: no zombie left


def test_a_finished_helper_is_not_waited_for_again() -> None:
    done = Stuck()
    done.terminated = True  # already exited
    BackgroundWarmUp(done).wait(timeout_s=300.0)
    assert len(done.joins) == 1  # one short look
