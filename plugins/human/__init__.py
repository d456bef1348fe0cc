"""Built-in human models: ``rig`` (the project's own) and ``mhr`` (Meta's TorchScript MHR)."""

from __future__ import annotations

from retarget_framework.plugins import ConfigEntry, hookimpl


@hookimpl
def retarget_framework_register() -> list[ConfigEntry]:
    from retarget_plugins.human import configs

    return configs.config_entries()
