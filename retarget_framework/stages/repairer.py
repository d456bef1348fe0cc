"""Hand repair: remove transient distal artifacts from a reconstruction."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

from retarget_framework.types import HumanMotion


@dataclass(frozen=True)
class RepairResult:
    motion: HumanMotion
    # The repairer's own statistics, metric key -> value, in the run's metrics (e.g.
    # ``reconstruction.roundtrip_outliers_before``); a repairer that changes nothing has none.
    metrics: dict[str, float | int] = field(default_factory=dict)


class Repairer(ABC):
    @abstractmethod
    def repair(self, motion: HumanMotion) -> RepairResult:
        """Return the repaired motion and the repairer's statistics."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
