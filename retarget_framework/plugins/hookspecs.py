"""Hook specifications of the ``retarget_framework`` plugin system (and nothing else)."""

from __future__ import annotations

from typing import Any

import pluggy

from retarget_framework.plugins.entry import ConfigEntry

PROJECT = "retarget_framework"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def retarget_framework_register() -> list[ConfigEntry]:  # type: ignore[empty-body]
    """Return the config entries (group, name, structured config) this plugin provides."""


@hookspec
def retarget_framework_check_robot(description: Any) -> Any:
    """What this plugin adds to ``retarget-plugins check``: the kinematics library it runs a
    robot in, as a :class:`~retarget_framework.robot_check.KinematicsLibrary` subclass the
    check loads the robot's URDF with and compares against Pinocchio (frame poses, joint
    limits), or ``None`` where the plugin has none or it does not apply to the robot
    ``description`` (a :class:`~retarget_framework.robot.RobotDescription`)."""
