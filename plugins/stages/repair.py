"""Hand repairers. ``none`` is the paper's "without model-space repair" configuration."""

from __future__ import annotations

from dataclasses import dataclass

from retarget_framework.plugins import ConfigEntry
from retarget_framework.stages.repairer import Repairer, RepairResult
from retarget_framework.temporal import roundtrip_outliers
from retarget_framework.types import HumanMotion


@dataclass
class NoRepairConfig:
    _target_: str = "retarget_plugins.stages.repair.NoRepair"


class NoRepair(Repairer):
    """Passes the motion through; still counts round-trip outliers for the metrics."""

    def repair(self, motion: HumanMotion) -> RepairResult:
        count = int(roundtrip_outliers(motion).sum())
        return RepairResult(motion, count, count)


def config_entries() -> list[ConfigEntry]:
    return [ConfigEntry("repair", "none", NoRepairConfig, "no hand repair")]
