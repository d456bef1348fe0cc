"""Shared fixtures: a seeded generator, the built-in robot, every installed robot, and demo
observations."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "osmesa")

SEED = 20261214  # the one seed every randomized test starts from


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(SEED)


@pytest.fixture(scope="session")
def haier():
    from retarget_framework.robot_yaml import UrdfRobot
    from retarget_plugins.robots.haier_s01 import ROBOT_FILE

    return UrdfRobot(str(ROBOT_FILE)).kinematics


def installed_robots() -> list[str]:
    """The robots that build with no setting; imported after MUJOCO_GL is set (a robot
    plugin's registration may load MuJoCo)."""
    from retarget_framework.plugins import complete_options

    return complete_options("robot")


@pytest.fixture(scope="session", params=installed_robots())
def installed_robot(request):
    """Each installed robot's kinematics, from its registered entry: installing a robot
    plugin (``pip install -e plugins/robots/g1``) adds its cases."""
    from retarget_framework.robot_check import load_robot

    return load_robot(request.param).kinematics
