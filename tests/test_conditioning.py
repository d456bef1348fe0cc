"""The conditioning list (retarget_framework/conditioning.py): steps in order, repeated
groups until the clearance changes nothing, what the metrics measure on."""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator

import numpy as np
import pytest

from retarget_framework.conditioning import (
    CONDITIONING_ROUNDS,
    DEFAULT_CONDITIONING,
    Conditioning,
    describe_steps,
    parse_conditioning,
)
from retarget_framework.errors import ConfigError
from retarget_framework.robot import RobotKinematics
from retarget_framework.stages import ClearanceAdjuster, ClearanceResult, Filter
from retarget_framework.types import RobotTrajectory

FRAMES = 12


class Recording(Filter):
    """Adds ``delta`` to every command; ``repeat`` > 1 repeats every frame (a retimer);
    ``identity`` returns its input object (``resample=none``)."""

    def __init__(self, name: str, calls: list[str], delta: float = 0.0, repeat: int = 1,
                 identity: bool = False) -> None:  # fmt: skip
        self.name, self.calls, self.delta, self.repeat = name, calls, delta, repeat
        self.identity = identity

    def apply(self, trajectory: RobotTrajectory, robot: RobotKinematics) -> RobotTrajectory:
        self.calls.append(self.name)
        if self.identity:
            return trajectory
        q = np.repeat(trajectory.q + self.delta, self.repeat, axis=0)
        return dataclasses.replace(
            trajectory,
            q=q,
            t=np.arange(q.shape[0]) / trajectory.fps,
            residual=np.repeat(trajectory.residual, self.repeat),
        )


class Clearance(ClearanceAdjuster):
    """Moves frame 3 on its first ``changes`` calls, or on the calls numbered in
    ``moves_on``; frame 5 stays infeasible."""

    def __init__(self, calls: list[str], changes: int = 0, moves_on: frozenset = frozenset()):
        self.calls, self.changes, self.moves_on, self.count = calls, changes, moves_on, 0

    def adjust(self, trajectory: RobotTrajectory, robot: RobotKinematics) -> ClearanceResult:
        self.calls.append("clearance")
        self.count += 1
        adjusted = np.zeros(trajectory.frames, dtype=bool)
        infeasible = np.zeros(trajectory.frames, dtype=bool)
        infeasible[5] = True
        notes: tuple[str, ...] = ()
        if self.changes > 0 or self.count - 1 in self.moves_on:
            self.changes -= 1
            adjusted[3] = True
            notes = ("1 frame(s) moved apart",)
            q = trajectory.q.copy()
            q[3] += 1e-3
            trajectory = dataclasses.replace(trajectory, q=q)
        return ClearanceResult(trajectory, adjusted, infeasible, np.zeros(trajectory.frames), notes)


@contextlib.contextmanager
def _untimed(stage: str) -> Iterator[None]:
    yield


def _commands(robot: RobotKinematics) -> RobotTrajectory:
    return RobotTrajectory(
        sequence="s",
        q=np.zeros((FRAMES, robot.n_commands)),
        names=robot.command_names,
        fps=30.0,
        t=np.arange(FRAMES) / 30.0,
        residual=np.zeros(FRAMES),
    )


def _run(haier, stages: dict, steps=DEFAULT_CONDITIONING):  # type: ignore[no-untyped-def]
    timing = {"clearance": "clearance", "filter": "filter", "limits": "limits"}
    timing["resample"] = "filter"
    full = {"clearance": None, "filter": None, "limits": None, "resample": None, **stages}
    return Conditioning(steps, full, _untimed, timing).run(_commands(haier), haier)


def test_the_default_list_runs_in_order_and_skips_a_group_after_an_identity(haier) -> None:
    calls: list[str] = []
    done = _run(
        haier,
        {
            "clearance": Clearance(calls, changes=2),
            "filter": Recording("filter", calls, delta=0.1),
            "limits": Recording("limits", calls),
            "resample": Recording("resample", calls, identity=True),
        },
    )
    # clearance moves a frame, the filter runs, the group runs until the clearance changes
    # nothing; the identity resampling leaves the second group nothing to do.
    assert calls == [
        "clearance",
        "filter",
        "limits",
        "clearance",
        "limits",
        "clearance",
        "resample",
    ]
    np.testing.assert_allclose(done.before_filter.q[3], 1e-3)  # the first clearance's output
    assert done.timed is done.final and done.at_motion is done.final
    assert done.clearance is not None and done.clearance.adjusted.nonzero()[0].tolist() == [3]
    assert done.clearance.infeasible is not None and done.clearance.infeasible[5]
    assert done.notes == ("1 frame(s) moved apart", "after the filter step, 1 frame(s) moved apart")


def test_a_group_whose_rounds_run_out_ends_on_its_first_step(haier) -> None:
    calls: list[str] = []
    _run(
        haier,
        {
            "clearance": Clearance(calls, changes=10**6),
            "filter": Recording("filter", calls),
            "limits": Recording("limits", calls),
        },
        steps=("filter", ("limits", "clearance")),
    )
    assert calls == ["filter", *["limits", "clearance"] * CONDITIONING_ROUNDS, "limits"]


def test_without_a_clearance_stage_a_group_runs_once_and_nothing_is_summarised(haier) -> None:
    calls: list[str] = []
    done = _run(haier, {"filter": Recording("filter", calls), "limits": Recording("limits", calls)})
    assert calls == ["filter", "limits"]  # resample=None: no step; the group is skipped
    assert done.clearance is None and done.last_infeasible is None


def test_after_a_resampling_the_group_runs_again_but_counts_apart(haier) -> None:
    calls: list[str] = []
    done = _run(
        haier,
        {
            "clearance": Clearance(calls, moves_on=frozenset({0, 1, 3})),  # 3: after resampling
            "filter": Recording("filter", calls),
            "limits": Recording("limits", calls),
            "resample": Recording("resample", calls, repeat=2),
        },
    )
    assert calls[-5:] == ["resample", "limits", "clearance", "limits", "clearance"]
    assert done.timed.frames == FRAMES and done.final.frames == 2 * FRAMES
    assert done.clearance is not None and done.clearance.adjusted.shape == (FRAMES,)
    assert done.last_infeasible is not None and done.last_infeasible.shape == (2 * FRAMES,)
    assert done.notes[-1] == "after the resample step, 1 frame(s) moved apart"


def test_a_step_that_changes_the_frames_is_measured_on_the_path_it_follows(haier) -> None:
    calls: list[str] = []
    done = _run(
        haier,
        {
            "clearance": Clearance(calls, changes=0),
            "filter": Recording("filter", calls, delta=0.1),
            "limits": Recording("limits", calls, delta=0.2, repeat=3),  # a retimer
        },
    )
    assert done.timed.frames == 3 * FRAMES  # the commands in their own (slower) timing
    assert done.at_motion.frames == FRAMES  # the filtered commands, under clearance
    np.testing.assert_allclose(done.at_motion.q, 0.1)
    assert calls[-1] == "clearance"  # the path's clearance


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ("filter", "not valid; expected a list"),
        (["filter", "smooth"], r"step 'smooth' is not valid.*clearance, filter, limits, resample"),
        ([["limits", 3]], "not valid"),
        (["clearance", ["limits", "clearance"]], "has no 'filter' step"),
        ([], "not valid"),
    ],
)
def test_a_bad_list_says_what_is_valid(value: object, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_conditioning(value)


def test_the_default_list_reads_as_the_config_writes_it() -> None:
    config = ["clearance", "filter", ["limits", "clearance"], "resample", ["limits", "clearance"]]
    assert parse_conditioning(config) == DEFAULT_CONDITIONING
    assert describe_steps(DEFAULT_CONDITIONING) == (
        "[clearance, filter, [limits, clearance], resample, [limits, clearance]]"
    )
