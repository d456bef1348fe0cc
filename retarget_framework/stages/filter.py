"""Command-level filters (temporal conditioning, resampling)."""

from __future__ import annotations

from abc import ABC, abstractmethod

from retarget_framework.robot import RobotKinematics
from retarget_framework.types import RobotTrajectory


class Filter(ABC):
    @abstractmethod
    def apply(self, trajectory: RobotTrajectory, robot: RobotKinematics) -> RobotTrajectory:
        """A new trajectory; commands stay inside the robot's limits."""

    def planned_frames(self, frames: int, fps: float) -> int:
        """How many frames :meth:`apply` will return for a trajectory of ``frames`` at
        ``fps`` [frames/s]; the engine asks before any work, so a setting that would give a
        degenerate result fails in the first second. Raises ``InputError`` (naming the
        option and what is valid) for such a setting. Default: the frames are kept."""
        return frames

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
