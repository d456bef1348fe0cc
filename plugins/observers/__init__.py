"""Built-in observation sources, registered through the ``retarget_framework`` entry point.

pluggy registers this module object, so the one hook implementation lives here and
collects the entries of every observer package below it.
"""

from __future__ import annotations

from retarget_framework.plugins import ConfigEntry, hookimpl


@hookimpl
def retarget_framework_register() -> list[ConfigEntry]:
    from retarget_plugins.observers import demo, dyn_hamr, multi, sam_body4d
    from retarget_plugins.observers.mocap import observer as mocap
    from retarget_plugins.observers.pose_file import observer as pose_file
    from retarget_plugins.observers.sam3d_body import observer as sam3d_body
    from retarget_plugins.observers.video import observer as video

    return [
        *demo.config_entries(),
        *sam3d_body.config_entries(),
        *sam_body4d.config_entries(),
        *dyn_hamr.config_entries(),
        *multi.config_entries(),
        *video.config_entries(),
        *pose_file.config_entries(),
        *mocap.config_entries(),
    ]
