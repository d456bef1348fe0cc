"""Hook specifications of the ``retarget_framework`` plugin system (and nothing else)."""

from __future__ import annotations

import pluggy

from retarget_framework.plugins.entry import ConfigEntry

PROJECT = "retarget_framework"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def retarget_framework_register() -> list[ConfigEntry]:  # type: ignore[empty-body]
    """Return the config entries (group, name, structured config) this plugin provides."""
