"""``robot=urdf``: any robot from a YAML description beside its URDF, without Python.

    retarget robot=urdf robot.description=my_robot.yaml +solver=placo

The description's keys are :mod:`retarget_framework.robot_yaml`'s; a package can also ship
``my_robot.yaml`` and register it as ``+robot=my_robot`` with one entry point in the
``retarget_framework.robots`` group (``docs/robot_plugins.md``).
"""

from __future__ import annotations

from retarget_framework.plugins import ConfigEntry, hookimpl
from retarget_framework.robot_yaml import UrdfRobotConfig


@hookimpl
def retarget_framework_register() -> list[ConfigEntry]:
    return [
        ConfigEntry(
            group="robot",
            name="urdf",
            node=UrdfRobotConfig,
            description="any robot from its YAML description and URDF (robot.description=<file>)",
        )
    ]
