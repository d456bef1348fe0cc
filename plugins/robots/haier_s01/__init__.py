"""The Haier S01: a fixed-base dual-arm robot with two 7-DoF arms and six-channel hands.

A robot as data: ``haier_s01.yaml`` (the description: arms, frames, hands, handshape presets,
reference pose) beside ``haier_s01.urdf``, which :mod:`.generate_urdf` writes from the one
table of its geometry and joint limits. The ``retarget_framework.robots`` entry point
``haier_s01`` registers the file as ``+robot=haier_s01`` (the generic
:class:`~retarget_framework.robot_yaml.UrdfRobot`); this package holds no plugin code.
"""

from __future__ import annotations

from pathlib import Path

ROBOT_FILE = Path(__file__).with_name("haier_s01.yaml")
URDF_PATH = Path(__file__).with_name("haier_s01.urdf")
