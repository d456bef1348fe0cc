"""Shared fixtures: a seeded generator, the built-in robot, and demo observations."""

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
