"""The SO(3) logarithm and its Jacobian, compiled: the palm term's residual log(R*ᵀ R(q))
and its derivative inside the objective's row kernel (:mod:`.batch_objective`), and as
array functions.
"""

from __future__ import annotations

import math

import numpy as np

from retarget_framework.jit import jit, jit_inline
from retarget_framework.types import FloatArray

SMALL_ANGLE_RAD = 1e-6  # below this, log3/Jlog3 use their Taylor series [rad]
NEAR_PI_RAD = 1e-6  # within this of π, log3 reads the axis from the symmetric part [rad]


# The product's one log3 and Jlog3 (Pinocchio's are the tests' oracle). Compiled because the
# objective's kernel takes them inside every row, where Pinocchio's Python calls cannot be
# made, and because they cost less: benchmarks/log3.py, 0.38–0.58 µs vs 1.16–1.57 µs per
# rotation for pin.log3 + pin.Jlog3 from Python, two per ~11 µs row.
@jit_inline
def log3_row(R: FloatArray, out: FloatArray) -> None:
    """Rotation vector (3,) of a rotation (3, 3), like ``pinocchio.log3``."""
    cos = min(1.0, max(-1.0, (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0))
    theta = math.acos(cos)
    v0, v1, v2 = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    if theta < SMALL_ANGLE_RAD:
        factor = 0.5 + theta * theta / 12.0
    else:
        factor = theta / (2.0 * math.sin(theta))
    out[0], out[1], out[2] = factor * v0, factor * v1, factor * v2
    if theta <= math.pi - NEAR_PI_RAD:
        return
    # sin θ ≈ 0 here: the axis comes from R + Rᵀ = 2 cos θ I + 2 (1 - cos θ) a aᵀ.
    a2 = np.empty(3)
    for i in range(3):
        a2[i] = max((R[i, i] - cos) / (1.0 - cos), 0.0)
    k = int(np.argmax(a2))
    ref_k = R[k, k]  # row k of the symmetric part ∝ a_k a: fixes the relative signs
    sign_k = 1.0 if ref_k > 0.0 else (-1.0 if ref_k < 0.0 else 0.0)
    axis = np.empty(3)
    for j in range(3):
        axis[j] = math.copysign(math.sqrt(a2[j]), 0.5 * (R[k, j] + R[j, k]) * sign_k)
    dot = axis[0] * v0 + axis[1] * v1 + axis[2] * v2
    sign = -1.0 if dot < 0.0 else 1.0
    for j in range(3):
        out[j] = theta * axis[j] * sign


@jit_inline
def jlog3_row(w: FloatArray, out: FloatArray) -> None:
    """Jacobian (3, 3) of log3 w.r.t. a local perturbation at rotation vector w (3,)
    (``pinocchio.Jlog3``): I + ½[w]× + (1/θ² − (1 + cos θ)/(2 θ sin θ)) [w]×²."""
    theta = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if theta < SMALL_ANGLE_RAD:
        alpha = 1.0 / 12.0
    else:
        alpha = 1.0 / theta**2 - (1.0 + math.cos(theta)) / (2.0 * theta * math.sin(theta))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    for i in range(3):
        for j in range(3):
            KK = K[i, 0] * K[0, j] + K[i, 1] * K[1, j] + K[i, 2] * K[2, j]
            out[i, j] = (1.0 if i == j else 0.0) + 0.5 * K[i, j] + alpha * KK


@jit
def _log3_rows(R: FloatArray, out: FloatArray) -> None:
    for n in range(R.shape[0]):
        log3_row(R[n], out[n])


@jit
def _jlog3_rows(w: FloatArray, out: FloatArray) -> None:
    for n in range(w.shape[0]):
        jlog3_row(w[n], out[n])


def log3(R: FloatArray) -> FloatArray:
    """Rotation vectors (N, 3) of rotations (N, 3, 3), like ``pinocchio.log3``."""
    R = np.ascontiguousarray(R, dtype=np.float64)
    out = np.empty((R.shape[0], 3))
    _log3_rows(R, out)
    return out


def jlog3(w: FloatArray) -> FloatArray:
    """Jacobians (N, 3, 3) of log3 w.r.t. a local perturbation, at rotation vectors (N, 3)
    (``pinocchio.Jlog3``)."""
    w = np.ascontiguousarray(w, dtype=np.float64)
    out = np.empty((w.shape[0], 3, 3))
    _jlog3_rows(w, out)
    return out
