"""Validators: checks of a finished trajectory (playback, limits, clearance)."""

from __future__ import annotations

from abc import ABC, abstractmethod

from retarget_framework.robot import RobotKinematics
from retarget_framework.types import RobotTrajectory


class Validator(ABC):
    # A strict validator makes a run whose written trajectory is unsafe (its
    # ``validation.*`` violation counts above zero) exit non-zero, after writing it.
    strict: bool = False

    @abstractmethod
    def validate(self, trajectory: RobotTrajectory, robot: RobotKinematics) -> dict[str, float]:
        """Flat ``validation.*`` metrics for one trajectory."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
