"""Conditioning: the IK commands become the written trajectory through an ordered list of
steps, the run's ``conditioning`` (``conf/config.yaml``).

A step names a command stage of the stage table (``clearance``, ``filter``, ``limits``,
``resample``); a stage the run does not have (``clearance=none``, ``limits=none``) is
skipped. A nested list is a *repeated group*: its steps run in order, round after round,
until a round in which no clearance step changed a frame (at most
:data:`CONDITIONING_ROUNDS` rounds; without a clearance step, one round). When the rounds
run out the group ends with its first step again, so ``[limits, clearance]`` ends on the
velocity limits, the hard guarantee, and a clearance violation left is counted and
reported. A group is not run again on the trajectory it already conditioned: after an
identity resampling (``resample=none`` returns its input), the second ``[limits,
clearance]`` of the default list is a no-op and is skipped.

The default, ``[clearance, filter, [limits, clearance], resample, [limits, clearance]]``:
the IK commands are moved apart where the arms come too close, smoothed, held to the
velocity limits and apart (a clearance change can make a step too fast; the limits can
pull a frame back toward its neighbours), resampled to the output rate, and held to both
again (a faster playback can re-create a violation).

Besides the written trajectory, the record keeps what the metrics measure: the commands
as the first filter step receives them (``temporal.*`` "before"), the commands at the
source rate in their own timing (the input of ``resample``: ``temporal.*`` "after"), and
the commands on the motion's frames, which fidelity is measured on — for a step that
changes the number of frames (``limits=retime``), the path it follows: its input under
clearance.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Any

import numpy as np

from retarget_framework.errors import ConfigError
from retarget_framework.robot import RobotKinematics
from retarget_framework.stages.clearance import ClearanceAdjuster, ClearanceSummary
from retarget_framework.stages.filter import Filter
from retarget_framework.types import BoolArray, RobotTrajectory

# The command stages a conditioning step can name (their stage-table groups).
STEPS: tuple[str, ...] = ("clearance", "filter", "limits", "resample")
DEFAULT_CONDITIONING: tuple[Any, ...] = (
    "clearance",
    "filter",
    ("limits", "clearance"),
    "resample",
    ("limits", "clearance"),
)
# Rounds of a repeated group before the run says which frames still violate one of them.
CONDITIONING_ROUNDS = 8

Step = str | tuple[str, ...]  # a stage's group, or a repeated group of them


def parse_conditioning(value: Any) -> tuple[Step, ...]:
    """The run's ``conditioning`` as steps, or a :class:`ConfigError` saying what is valid."""
    valid = (
        f"a list of {', '.join(STEPS)}, or of lists of them (a repeated group), e.g. "
        "[clearance, filter, [limits, clearance], resample, [limits, clearance]]"
    )
    if value is None:
        return DEFAULT_CONDITIONING
    if isinstance(value, str) or not isinstance(value, Sequence) or not value:
        raise ConfigError(f"conditioning={value!r} is not valid; expected {valid}")
    steps: list[Step] = []
    for item in value:
        group = (item,) if isinstance(item, str) else tuple(item)
        unknown = [s for s in group if s not in STEPS]
        if unknown or not group or not all(isinstance(s, str) for s in group):
            raise ConfigError(
                f"conditioning step {item!r} is not valid; expected {valid} (got unknown "
                f"{unknown or item!r})"
            )
        steps.append(item if isinstance(item, str) else group)
    if "filter" not in [s for step in steps for s in _names(step)]:
        raise ConfigError(
            f"conditioning={list(value)!r} has no 'filter' step (the temporal conditioning "
            "every run has; filter=none selects an identity filter)"
        )
    return tuple(steps)


def _names(step: Step) -> tuple[str, ...]:
    return (step,) if isinstance(step, str) else step


@dataclass(frozen=True)
class Conditioned:
    """One sequence's conditioning (module docstring).

    Attributes:
        before_filter: the commands as the first ``filter`` step receives them (T, C).
        timed: the commands at the source rate in their own timing: the input of the
            ``resample`` step (a retimed trajectory has more frames than the motion).
        at_motion: the conditioned commands on the motion's frames (T, C).
        final: the written trajectory.
        clearance: what the clearance steps did before resampling (None: no clearance).
        last_infeasible: (T_final,) frames still closer than the margin after the last
            repeated group that measured distances (None: none did), for the warnings.
        notes: what the clearance steps said, each after the step they followed.
    """

    before_filter: RobotTrajectory
    timed: RobotTrajectory
    at_motion: RobotTrajectory
    final: RobotTrajectory
    clearance: ClearanceSummary | None
    last_infeasible: BoolArray | None
    notes: tuple[str, ...]


Clock = Callable[[str], AbstractContextManager[None]]  # stage name -> a timing context


@dataclass
class _Repeat:
    """What one run of a repeated group measured."""

    adjusted: BoolArray
    infeasible: BoolArray | None
    notes: tuple[str, ...]


class Conditioning:
    """Runs a conditioning list over a trajectory with the run's command stages.

    Args:
        steps: from :func:`parse_conditioning`.
        stages: group -> the run's stage (None: the run has none; the step is skipped).
        clock: ``clock(stage)`` times a step under the stage table's clock name.
        timing: group -> that clock name.
    """

    def __init__(
        self,
        steps: Sequence[Step],
        stages: dict[str, Filter | ClearanceAdjuster | None],
        clock: Clock,
        timing: dict[str, str],
    ) -> None:
        self.steps = tuple(steps)
        self.stages = stages
        self.clock = clock
        self.timing = timing

    def run(self, commands: RobotTrajectory, robot: RobotKinematics) -> Conditioned:
        frames = commands.frames
        clearance = self.stages.get("clearance")
        adjusted = np.zeros(frames, dtype=bool)
        infeasible: BoolArray | None = None
        last_infeasible: BoolArray | None = None
        notes: list[str] = []
        trajectory = commands
        before_filter: RobotTrajectory | None = None
        timed: RobotTrajectory | None = None
        path_input: RobotTrajectory | None = None  # the input of a frame-changing step
        done: list[tuple[tuple[str, ...], RobotTrajectory]] = []  # a group and its output
        previous = "ik"
        for step in self.steps:
            if isinstance(step, str):
                if step == "filter" and before_filter is None:
                    before_filter = trajectory
                if step == "resample" and timed is None:
                    timed = trajectory
                resampled = timed is not None
                stage = self.stages.get(step)
                if stage is None:
                    continue
                before = trajectory
                if isinstance(stage, ClearanceAdjuster):
                    with self.clock(self.timing[step]):
                        result = stage.adjust(trajectory, robot)
                    trajectory = result.trajectory
                    if not resampled and result.adjusted.shape == adjusted.shape:
                        adjusted |= result.adjusted
                    notes.extend(self._after(previous, n) for n in result.notes)
                else:
                    with self.clock(self.timing[step]):
                        trajectory = stage.apply(trajectory, robot)
                if path_input is None and not resampled and trajectory.frames != frames:
                    path_input = before
                previous = step
                continue
            if any(group == step and out is trajectory for group, out in done):
                continue  # this group already conditioned this very trajectory
            resampled = timed is not None
            start = trajectory
            trajectory, repeat = self._repeat(step, trajectory, robot)
            done.append((step, trajectory))
            if path_input is None and not resampled and trajectory.frames != frames:
                path_input = start
            if not resampled:
                if repeat.adjusted.shape == adjusted.shape:
                    adjusted |= repeat.adjusted
                infeasible = repeat.infeasible
            last_infeasible = repeat.infeasible
            notes.extend(self._after(previous, n) for n in repeat.notes)
            previous = "+".join(step)
        if timed is None:
            timed = trajectory
        at_motion = timed
        if path_input is not None:
            at_motion = path_input
            if clearance is not None:
                assert isinstance(clearance, ClearanceAdjuster)
                with self.clock(self.timing["clearance"]):
                    path = clearance.adjust(path_input, robot)
                at_motion = path.trajectory
                adjusted |= path.adjusted
        return Conditioned(
            before_filter=before_filter if before_filter is not None else commands,
            timed=timed,
            at_motion=at_motion,
            final=trajectory,
            clearance=ClearanceSummary(adjusted, infeasible) if clearance is not None else None,
            last_infeasible=last_infeasible,
            notes=tuple(notes),
        )

    def _repeat(
        self, group: tuple[str, ...], trajectory: RobotTrajectory, robot: RobotKinematics
    ) -> tuple[RobotTrajectory, _Repeat]:
        """Run a repeated group (module docstring) over ``trajectory``."""
        adjusted: BoolArray = np.zeros(0, dtype=bool)
        infeasible: BoolArray | None = None
        notes: tuple[str, ...] = ()
        present = [(s, st) for s in group if (st := self.stages.get(s)) is not None]
        for _ in range(CONDITIONING_ROUNDS):
            changed = False
            for name, stage in present:
                if isinstance(stage, ClearanceAdjuster):
                    with self.clock(self.timing[name]):
                        result = stage.adjust(trajectory, robot)
                    adjusted = result.adjusted | (
                        adjusted if adjusted.shape == result.adjusted.shape else False
                    )
                    notes = result.notes or notes  # the last round that changed frames
                    if np.all(np.isfinite(result.min_distance_m)):
                        infeasible = result.infeasible
                    trajectory = result.trajectory
                    changed |= bool(result.adjusted.any())
                else:
                    with self.clock(self.timing[name]):
                        trajectory = stage.apply(trajectory, robot)
            if not changed:
                break
        else:
            first = self.stages.get(group[0])
            if first is not None:
                trajectory = self._apply(group[0], first, trajectory, robot)
        return trajectory, _Repeat(adjusted, infeasible, notes)

    def _apply(
        self,
        name: str,
        stage: Filter | ClearanceAdjuster,
        trajectory: RobotTrajectory,
        robot: RobotKinematics,
    ) -> RobotTrajectory:
        with self.clock(self.timing[name]):
            if isinstance(stage, ClearanceAdjuster):
                return stage.adjust(trajectory, robot).trajectory
            return stage.apply(trajectory, robot)

    @staticmethod
    def _after(previous: str, note: str) -> str:
        return note if previous == "ik" else f"after the {previous} step, {note}"


def describe_steps(steps: Sequence[Step]) -> str:
    """A conditioning list as the config writes it: ``[clearance, filter, [limits, ...]]``."""
    return "[" + ", ".join(s if isinstance(s, str) else describe_steps(s) for s in steps) + "]"
