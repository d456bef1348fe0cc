"""Validators: checks of a finished trajectory (playback, limits, clearance)."""

from __future__ import annotations

from abc import ABC, abstractmethod

from retarget_framework.robot import RobotKinematics
from retarget_framework.types import RobotTrajectory


class Validator(ABC):
    @abstractmethod
    def validate(self, trajectory: RobotTrajectory, robot: RobotKinematics) -> dict[str, float]:
        """Flat ``validation.*`` metrics for one trajectory."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
