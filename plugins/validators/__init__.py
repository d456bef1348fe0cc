"""Validators (``validator=``): MuJoCo playback."""

from __future__ import annotations

from typing import Any

from retarget_framework.plugins import ConfigEntry, hookimpl


@hookimpl
def retarget_framework_register() -> list[ConfigEntry]:
    from retarget_plugins.validators import playback

    return [*playback.config_entries()]


@hookimpl
def retarget_framework_check_robot(description: Any) -> Any:
    """MuJoCo, the validator's library, for ``retarget-plugins check`` (none for a robot
    that declares no MuJoCo model, ``mujoco_compatible=False``)."""
    from retarget_plugins.validators.playback import MujocoLibrary

    return MujocoLibrary if description.mujoco_compatible else None
