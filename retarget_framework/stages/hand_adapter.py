"""Hand adaptation: reconstructed hands -> robot hand channel commands."""

from __future__ import annotations

from abc import ABC, abstractmethod

from retarget_framework.robot import RobotKinematics
from retarget_framework.types import HandCommands, HumanMotion


class HandAdapter(ABC):
    @abstractmethod
    def adapt(self, motion: HumanMotion, robot: RobotKinematics) -> HandCommands:
        """Channel commands (T, H, n_channels) for both hands."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
