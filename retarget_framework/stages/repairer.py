"""Hand repair: remove transient distal artifacts from a reconstruction."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

from retarget_framework.types import HumanMotion


class RepairResult(NamedTuple):
    motion: HumanMotion
    outliers_before: int  # round-trip outliers detected in the input
    outliers_after: int  # round-trip outliers left in the output


class Repairer(ABC):
    @abstractmethod
    def repair(self, motion: HumanMotion) -> RepairResult:
        """Return the repaired motion and outlier counts before and after."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
