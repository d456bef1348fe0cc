"""The compiled SO(3) logarithm and its Jacobian (retarget_framework/so3.py) against
Pinocchio's, near 0 and π included."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from retarget_framework.so3 import jlog3, log3


def test_log3_and_jlog3_match_pinocchio():
    rotations = list(Rotation.random(200, random_state=7).as_matrix())
    axis = np.array([0.3, -0.5, 0.81])
    axis /= np.linalg.norm(axis)
    for angle in (0.0, 1e-8, 1e-3, np.pi - 1e-3, np.pi - 1e-8, np.pi):
        rotations.append(Rotation.from_rotvec(angle * axis).as_matrix())
    R = np.array(rotations)
    w = log3(R)
    want = np.array([pin.log3(r) for r in R])
    # At exactly π the sign of the axis is arbitrary; both give the same rotation.
    np.testing.assert_allclose(Rotation.from_rotvec(w).as_matrix(), R, atol=1e-9)
    np.testing.assert_allclose(w[:-1], want[:-1], atol=1e-7)
    away = np.linalg.norm(want, axis=1) < np.pi - 1e-2
    np.testing.assert_allclose(jlog3(w[away]), np.array([pin.Jlog3(r) for r in R[away]]), atol=1e-9)
