"""Target extraction: human motion -> robot-frame geometric targets."""

from __future__ import annotations

from abc import ABC, abstractmethod

from retarget_framework.robot import RobotKinematics
from retarget_framework.types import GeometricTargets, HumanMotion


class TargetExtractor(ABC):
    @abstractmethod
    def extract(self, motion: HumanMotion, robot: RobotKinematics) -> GeometricTargets:
        """Targets for every frame; ``robot`` supplies reference palm frames and scale only."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
