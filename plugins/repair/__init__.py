"""Hand repair (``repair=``): model-space re-interpolation of round-trip outliers, or none."""

from __future__ import annotations

from retarget_framework.plugins import ConfigEntry, hookimpl


@hookimpl
def retarget_framework_register() -> list[ConfigEntry]:
    from retarget_plugins.repair import roundtrip

    return [*roundtrip.config_entries()]
