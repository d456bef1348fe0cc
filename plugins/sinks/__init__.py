"""Sinks (``sinks.<name>=``): trajectory, metrics, report, plots, rerun, video, per-frame errors."""

from __future__ import annotations

from retarget_framework.plugins import ConfigEntry, hookimpl


@hookimpl
def retarget_framework_register() -> list[ConfigEntry]:
    from retarget_plugins.sinks import entries, frame_series

    return [*entries.config_entries(), *frame_series.config_entries()]
