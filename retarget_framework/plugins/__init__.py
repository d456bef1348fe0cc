"""Plugin system: hook specs, the config entry type and the plugin manager."""

from retarget_framework.plugins.entry import GROUPS, ConfigEntry
from retarget_framework.plugins.hookspecs import hookimpl
from retarget_framework.plugins.manager import (
    BrokenPlugin,
    broken_note,
    broken_plugins,
    complete_options,
    forget_plugins,
    options,
    plugin_manager,
    register_configs,
    registered_entries,
)

__all__ = [
    "GROUPS",
    "BrokenPlugin",
    "ConfigEntry",
    "broken_note",
    "broken_plugins",
    "complete_options",
    "forget_plugins",
    "hookimpl",
    "options",
    "plugin_manager",
    "register_configs",
    "registered_entries",
]
