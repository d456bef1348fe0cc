"""Config entries for the built-in sinks (group ``sink``, placed at ``sinks.<name>``)."""

from __future__ import annotations

from dataclasses import dataclass

from retarget_framework.plugins import ConfigEntry


@dataclass
class TrajectorySinkConfig:
    _target_: str = "retarget_plugins.stages.sinks.TrajectorySink"


@dataclass
class MetricsSinkConfig:
    _target_: str = "retarget_plugins.stages.sinks.MetricsSink"


@dataclass
class ReportSinkConfig:
    _target_: str = "retarget_plugins.stages.sinks.ReportSink"


def config_entries() -> list[ConfigEntry]:
    return [
        ConfigEntry("sink", "trajectory", TrajectorySinkConfig, "trajectory.npz and .csv"),
        ConfigEntry("sink", "metrics", MetricsSinkConfig, "metrics.json"),
        ConfigEntry("sink", "report", ReportSinkConfig, "report.md"),
    ]
