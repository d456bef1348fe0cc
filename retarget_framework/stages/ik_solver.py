"""IK solvers: geometric targets -> arm joint angles, frame by frame."""

from __future__ import annotations

from abc import ABC, abstractmethod

from retarget_framework.robot import RobotKinematics
from retarget_framework.types import GeometricTargets, IKResult


class IKSolver(ABC):
    """Solves every frame from the robot's reference configuration (frame-independent)."""

    @abstractmethod
    def solve(self, targets: GeometricTargets, robot: RobotKinematics) -> IKResult:
        """Arm joint angles (T, A) within limits, with per-frame residuals."""

    def warm_up(self, robot: RobotKinematics) -> None:
        """Compile or load what solving needs (e.g. numba kernels), by solving a frame of
        no consequence. The engine calls it in a helper process at the start of a run, so
        a first run's compilation overlaps the observation and reconstruction on another
        core and fills the kernel cache the solving then loads from."""
        return None  # nothing to prepare

    def close(self) -> None:
        """Release what the solver keeps between sequences (e.g. worker processes); the
        engine calls it when a run ends. A later :meth:`solve` may start them again."""
        return None  # a solver that keeps nothing has nothing to release

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
