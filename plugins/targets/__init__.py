"""Target extractors (``targets=``): relative geometry (the paper) and absolute positions
(the baseline)."""

from __future__ import annotations

from retarget_framework.plugins import ConfigEntry, hookimpl


@hookimpl
def retarget_framework_register() -> list[ConfigEntry]:
    from retarget_plugins.targets import geometry

    return [*geometry.config_entries()]
