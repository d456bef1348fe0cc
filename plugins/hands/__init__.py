"""Built-in hand adapter plugins."""

from __future__ import annotations

from retarget_framework.plugins import ConfigEntry, hookimpl


@hookimpl
def retarget_framework_register() -> list[ConfigEntry]:
    from retarget_plugins.hands import handshape, hold

    return [*hold.config_entries(), *handshape.config_entries()]
