"""The one thing a plugin registers: a structured config whose ``_target_`` builds a stage."""

from __future__ import annotations

from dataclasses import dataclass, is_dataclass
from typing import Any

from retarget_framework.errors import PluginError
from retarget_framework.stages.table import GROUPS as STAGE_GROUPS

# Config groups a plugin may register into, and the ABC each one builds: the stage table's.
GROUPS: dict[str, str] = {group: abc.__name__ for group, abc in STAGE_GROUPS.items()}


@dataclass(frozen=True)
class ConfigEntry:
    """A selectable option: ``+<group>=<name>`` instantiates ``node``'s ``_target_``.

    Attributes:
        group: config group (one of :data:`GROUPS`).
        name: option name within the group.
        node: structured-config dataclass type (unfrozen) with a ``_target_`` field.
        description: one line shown by ``retarget-plugins``.
    """

    group: str
    name: str
    node: type[Any]
    description: str

    def __post_init__(self) -> None:
        if self.group not in GROUPS:
            raise PluginError(
                f"config entry {self.name!r} names unknown group {self.group!r}; "
                f"valid groups: {', '.join(sorted(GROUPS))}"
            )
        if not (isinstance(self.node, type) and is_dataclass(self.node)):
            raise PluginError(
                f"config entry {self.group}/{self.name}: node must be a dataclass type"
            )
        params = getattr(self.node, "__dataclass_params__", None)
        if params is not None and params.frozen:
            raise PluginError(
                f"config entry {self.group}/{self.name}: {self.node.__name__} is frozen; Hydra "
                "makes frozen nodes read-only, which breaks overrides and sweeps"
            )
        if "_target_" not in self.node.__dataclass_fields__:
            raise PluginError(
                f"config entry {self.group}/{self.name}: {self.node.__name__} has no _target_"
            )
