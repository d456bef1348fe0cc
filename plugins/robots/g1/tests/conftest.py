"""Fixtures of the G1 plugin's tests (run with ``python -m pytest plugins/robots/g1/tests``)."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "osmesa")


@pytest.fixture(scope="session")
def g1():
    from retarget_g1 import G1

    return G1().kinematics
