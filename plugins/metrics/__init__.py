"""Metric families (``metrics.<name>=``): retargeting fidelity, its truth, the task, the
command trajectory's temporal statistics, the hands, the reconstruction and its truth, and
the round-trip outliers."""

from __future__ import annotations

from retarget_framework.plugins import ConfigEntry, hookimpl


@hookimpl
def retarget_framework_register() -> list[ConfigEntry]:
    from retarget_plugins.metrics import families

    return families.config_entries()
