"""Bilateral clearance: keep the two arms' geometry apart (the paper's section II).

"Bilateral poses are adjusted when necessary to maintain geometric clearance." The stage
runs on command trajectories, after the hand adapter and again after temporal
conditioning (which can pull a pose back toward its neighbours); it reports what it
changed, so the report and metrics can say how often the retargeted pose was edited.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import NamedTuple

from retarget_framework.robot import RobotKinematics
from retarget_framework.types import BoolArray, FloatArray, RobotTrajectory


class ClearanceResult(NamedTuple):
    trajectory: RobotTrajectory  # the adjusted trajectory (same frames and commands)
    adjusted: BoolArray  # (T,) frames whose commands were changed
    infeasible: BoolArray  # (T,) frames still closer than the margin afterwards
    # (T,) closest cross-arm distance after adjustment [m] where it is nearer than the
    # margin; a stage may report a lower bound of at least the margin elsewhere.
    min_distance_m: FloatArray
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class ClearanceSummary:
    """What the clearance stage did over one sequence's conditioning, before resampling
    (:class:`~retarget_framework.conditioning.Conditioned`)."""

    adjusted: BoolArray  # (T,) motion frames the stage changed in any of its steps
    # (T,) frames still closer than the margin after the last repeated group that measured
    # distances (None: none did).
    infeasible: BoolArray | None


class ClearanceAdjuster(ABC):
    @abstractmethod
    def adjust(self, trajectory: RobotTrajectory, robot: RobotKinematics) -> ClearanceResult:
        """The trajectory with every frame at least the stage's margin apart, where it can."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
