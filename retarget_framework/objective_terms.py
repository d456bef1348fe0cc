"""The terms of the IK objective (eq. 14): term names, weights, one frame's targets, and
the compiled residual rows of an arm.

:class:`~retarget_framework.batch_objective.BatchObjective` evaluates them over a row
axis; :class:`~retarget_framework.objective.FrameObjective` is its one-row view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from retarget_framework.geometry import EPS_LENGTH
from retarget_framework.jit import jit, jit_inline
from retarget_framework.ranges import at_least, ranges
from retarget_framework.types import N_HANDS, FloatArray, GeometricTargets

ARM_TERMS = ("upper_arm", "forearm", "bend", "flexion", "position")
ALL_TERMS = (*ARM_TERMS, "palm", "bilateral")
MIN_SIN_FLEXION = 1e-6  # below this dθ/dq is undefined (arm straight); the term is dropped


@ranges(
    upper_arm=at_least(0.0, "a term weight [cost / unit²]; 0 drops the term"),
    forearm=at_least(0.0, "a term weight [cost / unit²]; 0 drops the term"),
    bend=at_least(0.0, "a term weight [cost / unit²]; 0 drops the term"),
    flexion=at_least(0.0, "a term weight [cost / unit²]; 0 drops the term"),
    palm=at_least(0.0, "a term weight [cost / unit²]; 0 drops the term"),
    position=at_least(0.0, "a term weight [cost / unit²]; 0 drops the term"),
    bilateral_x=at_least(0.0, "a term weight [cost / unit²]; 0 drops the term"),
    bilateral_y=at_least(0.0, "a term weight [cost / unit²]; 0 drops the term"),
    regularization=at_least(0.0, "a term weight [cost / unit²]; 0 drops the term"),
)
@dataclass
class ObjectiveWeights:
    """Weights λ of eq. (14); shared by every solver's config (unfrozen: Hydra overrides).

    Attributes:
        upper_arm, forearm: λ_u, λ_f [cost / unit²].
        bend: λ_b, further scaled per frame by the observability weight w_b.
        flexion: λ_θ [cost / rad²].
        palm: λ_R [cost / rad²].
        position: elbow/wrist position weight of the absolute-position baseline [cost / m²].
        bilateral_x, bilateral_y: λ_x, λ_y of eq. (8) [cost / shoulder-width²].
        regularization: pull toward the reference configuration [cost / rad²]; it also
            ranks the candidates, so it resolves redundancy consistently across frames.
    """

    upper_arm: float = 1.0
    forearm: float = 1.0
    bend: float = 0.2
    flexion: float = 0.2
    palm: float = 0.3
    position: float = 25.0
    bilateral_x: float = 0.5
    bilateral_y: float = 2.0
    regularization: float = 1e-5


class FrameTargets(NamedTuple):
    """One frame's slice of :class:`GeometricTargets` (arrays per side, H first)."""

    active: np.ndarray  # (H,) bool
    palm_rotation: FloatArray  # (H, 3, 3)
    palm_weight: FloatArray  # (H,)
    upper_arm: FloatArray | None  # (H, 3)
    forearm: FloatArray | None
    flexion: FloatArray | None  # (H,)
    bend_dir: FloatArray | None  # (H, 3)
    bend_weight: FloatArray | None  # (H,)
    elbow_position: FloatArray | None  # (H, 3)
    wrist_position: FloatArray | None  # (H, 3)
    relation: FloatArray | None  # (2,)
    bilateral_weight: float


def frame_targets(targets: GeometricTargets, t: int) -> FrameTargets:
    """Slice frame ``t`` out of a sequence's targets."""

    def pick(a: FloatArray | None) -> FloatArray | None:
        return None if a is None else a[t]

    return FrameTargets(
        active=targets.active[t],
        palm_rotation=targets.palm_rotation_robot[t],
        palm_weight=(np.ones(N_HANDS) if targets.palm_weight is None else targets.palm_weight[t]),
        upper_arm=pick(targets.upper_arm_dir_robot),
        forearm=pick(targets.forearm_dir_robot),
        flexion=pick(targets.elbow_flexion_rad),
        bend_dir=pick(targets.elbow_bend_dir_robot),
        bend_weight=pick(targets.elbow_bend_weight),
        elbow_position=pick(targets.elbow_position_robot),
        wrist_position=pick(targets.wrist_position_robot),
        relation=pick(targets.wrist_relation),
        bilateral_weight=(
            0.0 if targets.bilateral_weight is None else float(targets.bilateral_weight[t])
        ),
    )


# Per side, in this order: upper arm, forearm, flexion, bend, wrist position, elbow position.
ARM_ROW_TARGETS = 16  # u* (3), f* (3), θ* (1), b* (3), wrist p* (3), elbow p* (3)
ARM_ROWS_MAX = 16  # residual rows the arm terms of one side can produce


@jit_inline
def _unit(v: FloatArray, Jv: FloatArray, jac: bool, n: FloatArray, Jn: FloatArray) -> float:
    """n = v/|v| and, if ``jac``, dn/dq = (I - n nᵀ) Jv / |v| (zeros below EPS_LENGTH);
    returns |v|."""
    norm = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if norm < EPS_LENGTH:
        n[:] = 0.0
        if jac:
            Jn[:] = 0.0
        return norm
    for i in range(3):
        n[i] = v[i] / norm
    if jac:
        for j in range(Jv.shape[1]):
            dot = n[0] * Jv[0, j] + n[1] * Jv[1, j] + n[2] * Jv[2, j]
            for i in range(3):
                Jn[i, j] = (Jv[i, j] - n[i] * dot) / norm
    return norm


@jit_inline
def put_rows(r: FloatArray, J: FloatArray, row: int, value: FloatArray, Jv: FloatArray,
         weight: float, jac: bool) -> int:  # fmt: skip
    """Rows ``sqrt(weight) · value`` (k,) and ``sqrt(weight) · Jv`` (k, A) at ``row``;
    returns the next row (nothing for weight <= 0)."""
    if weight <= 0.0:
        return row
    s = math.sqrt(weight)
    for i in range(value.shape[0]):
        r[row + i] = s * value[i]
        if jac:
            for j in range(Jv.shape[1]):
                J[row + i, j] = s * Jv[i, j]
    return row + value.shape[0]


@jit_inline
def _unit_difference(
    a: FloatArray, b: FloatArray, Ja: FloatArray, Jb: FloatArray, jac: bool,
    d: FloatArray, Jd: FloatArray, n: FloatArray, Jn: FloatArray,
) -> None:  # fmt: skip
    """n = unit(a - b) and, if ``jac``, its Jacobian from Ja - Jb (d, Jd: scratch)."""
    for i in range(3):
        d[i] = a[i] - b[i]
        if jac:
            for j in range(Ja.shape[1]):
                Jd[i, j] = Ja[i, j] - Jb[i, j]
    _unit(d, Jd, jac, n, Jn)


@jit_inline
def _put_difference(r: FloatArray, J: FloatArray, row: int, x: FloatArray, target: FloatArray,
                    offset: int, Jx: FloatArray, weight: float, jac: bool) -> int:  # fmt: skip
    """:func:`put_rows` of ``x - target[offset:offset + 3]`` (3,) and ``Jx`` (3, A)."""
    if weight <= 0.0:
        return row
    s = math.sqrt(weight)
    for i in range(3):
        r[row + i] = s * (x[i] - target[offset + i])
        if jac:
            for j in range(Jx.shape[1]):
                J[row + i, j] = s * Jx[i, j]
    return row + 3


@jit_inline
def arm_rows(
    pS: FloatArray, pE: FloatArray, pW: FloatArray,
    JS: FloatArray, JE: FloatArray, JW: FloatArray, jac: bool,
    target: FloatArray, weight: FloatArray, work: tuple, r: FloatArray, J: FloatArray,
) -> int:  # fmt: skip
    """The arm terms of one side (the table of :mod:`retarget_framework.objective`): positions (3,),
    linear Jacobians (3, A) of shoulder, elbow and wrist, ``target``
    (:data:`ARM_ROW_TARGETS`,) and ``weight`` (6,) per term (0 = off), into ``r`` and
    ``J`` from row 0; returns the rows written. ``work`` is :func:`arm_rows_work`'s
    scratch, allocated once by the caller (the kernel runs ~10⁵-10⁶ times per sequence)."""
    A = JS.shape[1]
    u, f, g, b, d, value, Ju, Jf, Jg, Jb, Jd, Jt = work
    row = 0
    # Element-wise loops, no array expressions: each would allocate a temporary, and
    # allocation dominated the kernel's time.
    if weight[0] > 0.0 or weight[1] > 0.0 or weight[2] > 0.0 or weight[3] > 0.0:
        _unit_difference(pE, pS, JE, JS, jac, d, Jd, u, Ju)
        _unit_difference(pW, pE, JW, JE, jac, d, Jd, f, Jf)
        row = _put_difference(r, J, row, u, target, 0, Ju, weight[0], jac)
        row = _put_difference(r, J, row, f, target, 3, Jf, weight[1], jac)
        c = min(1.0, max(-1.0, u[0] * f[0] + u[1] * f[1] + u[2] * f[2]))
        if weight[2] > 0.0:
            sin_t = math.sqrt(max(0.0, 1.0 - c * c))
            if sin_t > MIN_SIN_FLEXION:
                if jac:
                    for j in range(A):
                        Jt[0, j] = -(
                            f[0] * Ju[0, j] + f[1] * Ju[1, j] + f[2] * Ju[2, j]
                            + u[0] * Jf[0, j] + u[1] * Jf[1, j] + u[2] * Jf[2, j]
                        ) / sin_t  # fmt: skip
                value[0] = math.acos(c) - target[6]
                row = put_rows(r, J, row, value[:1], Jt, weight[2], jac)
        if weight[3] > 0.0:
            for i in range(3):
                g[i] = f[i] - c * u[i]
            if jac:
                for j in range(A):
                    s = (
                        f[0] * Ju[0, j] + f[1] * Ju[1, j] + f[2] * Ju[2, j]
                        + u[0] * Jf[0, j] + u[1] * Jf[1, j] + u[2] * Jf[2, j]
                    )  # fmt: skip
                    for i in range(3):
                        Jg[i, j] = Jf[i, j] - u[i] * s - c * Ju[i, j]
            norm = _unit(g, Jg, jac, b, Jb)
            if norm > MIN_SIN_FLEXION:
                row = _put_difference(r, J, row, b, target, 7, Jb, weight[3], jac)
    row = _put_difference(r, J, row, pW, target, 10, JW, weight[4], jac)
    row = _put_difference(r, J, row, pE, target, 13, JE, weight[5], jac)
    return row


@jit
def arm_rows_work(A: int) -> tuple:
    """Scratch of :func:`arm_rows` for A arm joints."""
    return (np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3),
            np.empty((3, A)), np.empty((3, A)), np.empty((3, A)), np.empty((3, A)),
            np.empty((3, A)), np.empty((1, A)))  # fmt: skip
