"""Config entries for the built-in sinks (group ``sink``, placed at ``sinks.<name>``)."""

from __future__ import annotations

from dataclasses import dataclass

from omegaconf import II

from retarget_framework.plugins import ConfigEntry
from retarget_framework.ranges import between, ranges


@dataclass
class TrajectorySinkConfig:
    _target_: str = "retarget_plugins.sinks.files.TrajectorySink"


@dataclass
class MetricsSinkConfig:
    _target_: str = "retarget_plugins.sinks.files.MetricsSink"


@dataclass
class ReportSinkConfig:
    _target_: str = "retarget_plugins.sinks.files.ReportSink"


@ranges(
    dpi=between(10, 1200, "[dots per inch]"),
)
@dataclass
class PlotsSinkConfig:
    _target_: str = "retarget_plugins.sinks.plots.PlotsSink"
    enabled: bool = True
    dpi: int = 80


# `enabled` follows the run-level switch (`output.rerun=true`, `output.video=true`) by
# interpolation, so the engine needs no special case; `sinks.rerun.enabled=` still
# overrides one sink alone. OmegaConf accepts an interpolation as a bool field's default
# and checks the type when it resolves; `oc.select` falls back to false where there is no
# run config around the node (an entry instantiated on its own).
@ranges(
    jpeg_quality=between(1, 100, "JPEG quality"),
)
@dataclass
class RerunSinkConfig:
    _target_: str = "retarget_plugins.sinks.rerun.RerunSink"
    enabled: bool = II("oc.select:output.rerun,false")
    images: bool = True
    jpeg_quality: int = 80


@ranges(
    height=between(16, 4320, "[px]"),
)
@dataclass
class VideoSinkConfig:
    _target_: str = "retarget_plugins.sinks.video.VideoSink"
    enabled: bool = II("oc.select:output.video,false")
    height: int = 360
    codec: str = "mp4v"


def config_entries() -> list[ConfigEntry]:
    return [
        ConfigEntry("sink", "trajectory", TrajectorySinkConfig, "trajectory.npz and .csv"),
        ConfigEntry("sink", "metrics", MetricsSinkConfig, "metrics.json"),
        ConfigEntry("sink", "report", ReportSinkConfig, "report.md"),
        ConfigEntry("sink", "plots", PlotsSinkConfig, "PNG plots embedded in report.md"),
        ConfigEntry("sink", "rerun", RerunSinkConfig, "recording.rrd (with output.rerun=true)"),
        ConfigEntry("sink", "video", VideoSinkConfig, "side_by_side.mp4 (with output.video=true)"),
    ]
