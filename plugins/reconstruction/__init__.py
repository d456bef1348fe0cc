"""Reconstructors (``reconstruction=``): the unified optimisation and the frame-wise,
video-level and late-fusion baselines."""

from __future__ import annotations

from retarget_framework.plugins import ConfigEntry, hookimpl


@hookimpl
def retarget_framework_register() -> list[ConfigEntry]:
    from retarget_plugins.reconstruction import configs, framewise

    return [*framewise.config_entries(), *configs.config_entries()]
