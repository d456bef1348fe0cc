"""Sinks: write a sequence's results somewhere."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from retarget_framework.robot import RobotKinematics
from retarget_framework.stages.clearance import ClearanceSummary
from retarget_framework.types import (
    GeometricTargets,
    HandCommands,
    HumanMotion,
    IKResult,
    Observations,
    RobotTrajectory,
)


@dataclass(frozen=True)
class RunContext:
    """Where and what a run is: the sequence directory and a description of every stage."""

    sequence_dir: Path
    stages: dict[str, str]  # stage -> repr of the configured plugin
    settings: dict[str, Any]  # the resolved run configuration


@dataclass(frozen=True)
class SequenceResult:
    """Everything one sequence produced, handed to every sink."""

    observations: Observations
    motion: HumanMotion
    targets: GeometricTargets
    ik: IKResult
    hands: HandCommands
    trajectory_before_filter: RobotTrajectory
    trajectory: RobotTrajectory
    robot: RobotKinematics
    metrics: dict[str, float | int | str]
    warnings: list[str] = field(default_factory=list)
    nan_reasons: dict[str, str] = field(default_factory=dict)  # NaN metric key -> why undefined
    # Per-frame evaluation series (name -> array with frames first) behind the metrics,
    # frame-aligned with ``motion`` (e.g. "retarget.forearm_deg": (T, H) [deg]).
    series: dict[str, Any] = field(default_factory=dict)
    # The conditioned commands on the motion's frames, which fidelity is measured on (a
    # retimed trajectory's path), and at the source rate in their own timing (what
    # ``temporal.*`` describe); both are ``trajectory`` when not given.
    trajectory_at_motion: RobotTrajectory | None = None
    trajectory_timed: RobotTrajectory | None = None
    clearance: ClearanceSummary | None = None  # what the clearance stage did (None: no stage)
    motion_before_repair: HumanMotion | None = None  # the reconstruction (None: ``motion``)

    @property
    def at_motion(self) -> RobotTrajectory:
        """The conditioned commands on the motion's frames (``trajectory_at_motion``)."""
        at_motion = self.trajectory_at_motion
        return at_motion if at_motion is not None else self.trajectory

    @property
    def timed(self) -> RobotTrajectory:
        """The commands at the source rate in their own timing (``trajectory_timed``)."""
        return self.trajectory_timed if self.trajectory_timed is not None else self.trajectory


class Sink(ABC):
    """Writes a sequence's results.

    Attributes:
        publishes_metrics: this sink writes the metrics out (``metrics.json``,
            ``report.md``). The engine fills in ``timing.sinks_s`` (the time of the sinks
            that ran before) for the first such sink and keeps it for every later one,
            so every file that shows the metrics shows the same numbers; run the
            publishing sinks last so the figure covers the others.
    """

    publishes_metrics: bool = False

    @abstractmethod
    def write(self, result: SequenceResult, context: RunContext) -> list[Path]:
        """Write this sink's files into ``context.sequence_dir`` atomically; return them."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
