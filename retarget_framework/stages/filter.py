"""Command-level filters (temporal conditioning, resampling)."""

from __future__ import annotations

from abc import ABC, abstractmethod

from retarget_framework.robot import RobotKinematics
from retarget_framework.types import RobotTrajectory


class Filter(ABC):
    @abstractmethod
    def apply(self, trajectory: RobotTrajectory, robot: RobotKinematics) -> RobotTrajectory:
        """A new trajectory; commands stay inside the robot's limits."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
