"""Cross-arm clearance (``clearance=``): the bilateral repair under the velocity limits, or none."""

from __future__ import annotations

from retarget_framework.plugins import ConfigEntry, hookimpl


@hookimpl
def retarget_framework_register() -> list[ConfigEntry]:
    from retarget_plugins.clearance import bilateral

    return [*bilateral.config_entries()]
