"""Built-in observation sources, registered through the ``retarget_framework`` entry point.

pluggy registers this module object, so the one hook implementation lives here and
collects the entries of every observer package below it.
"""

from __future__ import annotations

from retarget_framework.plugins import ConfigEntry, hookimpl


@hookimpl
def retarget_framework_register() -> list[ConfigEntry]:
    from retarget_plugins.observers import demo

    return [*demo.config_entries()]
