"""Built-in generic stages: reconstruction, repair, targets, filters."""

from __future__ import annotations

from typing import Any

from retarget_framework.plugins import ConfigEntry, hookimpl


@hookimpl
def retarget_framework_register() -> list[ConfigEntry]:
    from retarget_plugins.stages import (
        clearance,
        filters,
        frame_series,
        limits,
        reconstruction,
        reconstruction_configs,
        repair,
        sink_entries,
        targets,
        validators,
    )

    return [
        *reconstruction.config_entries(),
        *reconstruction_configs.config_entries(),
        *repair.config_entries(),
        *targets.config_entries(),
        *filters.config_entries(),
        *limits.config_entries(),
        *clearance.config_entries(),
        *sink_entries.config_entries(),
        *frame_series.config_entries(),
        *validators.config_entries(),
    ]


@hookimpl
def retarget_framework_check_robot(description: Any) -> Any:
    """MuJoCo, the validator's library, for ``retarget-plugins check`` (none for a robot
    that declares no MuJoCo model, ``mujoco_compatible=False``)."""
    from retarget_plugins.stages.validators import MujocoLibrary

    return MujocoLibrary if description.mujoco_compatible else None
