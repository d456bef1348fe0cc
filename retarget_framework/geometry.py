"""Geometric attributes of the paper's section V, vectorised over frames and sides.

All functions take camera- or robot-frame arrays with frames first and return arrays of
the same leading shape. They are shared by the target extractors (to build targets) and
by the metrics (to measure what a trajectory achieved), so both use one definition.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from retarget_framework.types import (
    HAND_INDEX,
    HAND_LITTLE,
    HAND_MIDDLE,
    HAND_WRIST,
    LEFT,
    R_CAMERA_TO_ROBOT,
    RIGHT,
    FloatArray,
)

EPS_LENGTH = 1e-9  # below this a vector has no direction [m]
MIN_DEPTH_M = 1e-6  # a point at or behind this depth has no projection [m]


def unit(
    v: FloatArray, axis: int = -1, *, min_norm: float = EPS_LENGTH, undefined: float = 0.0
) -> FloatArray:
    """Normalise along ``axis``. A vector no longer than ``min_norm`` (in ``v``'s units) has
    no direction: it becomes ``undefined`` in every component (0: the zero vector; NaN:
    "undefined" that propagates). A non-finite vector becomes ``undefined`` too."""
    v = np.asarray(v)
    n = np.linalg.norm(v, axis=axis, keepdims=True)
    return np.divide(v, n, out=np.full(v.shape, undefined), where=n > min_norm)


def project(
    points_camera: FloatArray, K: FloatArray, min_depth_m: float = MIN_DEPTH_M
) -> FloatArray:
    """(..., 2) pixels of (..., 3) camera points [m] through the pinhole intrinsics K (3, 3);
    NaN where a point is not in front of the camera (depth <= ``min_depth_m``) or not finite.

    The product's one camera projection (observers, metrics, sinks); the unified
    reconstruction's compiled terms differentiate the same pinhole in closed form."""
    points = np.asarray(points_camera)
    uvw = points @ np.asarray(K).T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = uvw[..., :2] / uvw[..., 2:3]
    return np.where(points[..., 2:3] > min_depth_m, uv, np.nan)


def camera_to_robot(v_camera: FloatArray) -> FloatArray:
    """Apply the fixed camera->robot axis map (x, y, z) -> (-z, x, -y) to (..., 3) vectors."""
    return np.asarray(v_camera) @ R_CAMERA_TO_ROBOT.T


class ArmGeometry(NamedTuple):
    """Eq. (5)-(6) quantities; every array (..., H, ...) in robot-aligned axes."""

    upper_arm: FloatArray  # (..., 3) unit u
    forearm: FloatArray  # (..., 3) unit f
    flexion_rad: FloatArray  # (...,) theta = arccos(u.f)
    bend_dir: FloatArray  # (..., 3) unit b (zero where undefined)
    bend_weight: FloatArray  # (...,) observability of b in [0, 1]


def bend_observability(
    flexion_rad: FloatArray, full_weight_deg: float, zero_weight_deg: float = 0.0
) -> FloatArray:
    """Weight of the bending direction in [0, 1]: 0 up to ``zero_weight_deg`` of flexion,
    1 from ``full_weight_deg``, quadratic in sin(theta) between.

    |f - (u.f)u| = sin(theta), so the direction's error from landmark noise grows as
    1/sin(theta) and its variance as 1/sin²(theta): an inverse-variance weight falls
    quadratically as the arm straightens. Below a resting arm's flexion (about 15°) a
    centimetre of reconstruction noise turns the direction by tens of degrees, so it gets
    no weight at all and the upper-arm twist is left to the regularization.
    """
    s_zero = np.sin(np.deg2rad(zero_weight_deg))
    s_full = np.sin(np.deg2rad(full_weight_deg))
    ramp = (np.sin(flexion_rad) - s_zero) / max(s_full - s_zero, 1e-12)
    return np.clip(ramp, 0.0, 1.0) ** 2


def arm_geometry(
    shoulder: FloatArray,
    elbow: FloatArray,
    wrist: FloatArray,
    *,
    full_weight_deg: float = 30.0,
    zero_weight_deg: float = 0.0,
) -> ArmGeometry:
    """Segment directions, flexion and bending direction from (..., 3) joint positions.

    Positions must already be in the axes the result should be in (robot-aligned for
    targets; the robot base for robot features).
    """
    u = unit(elbow - shoulder)
    f = unit(wrist - elbow)
    c = np.clip(np.sum(u * f, axis=-1), -1.0, 1.0)
    theta = np.arccos(c)
    b = unit(f - c[..., None] * u)
    return ArmGeometry(u, f, theta, b, bend_observability(theta, full_weight_deg, zero_weight_deg))


NATURAL_BEND_ROBOT = np.array([1.0, 0.0, -1.0]) / np.sqrt(2.0)  # forward and down


def natural_bend(upper_arm: FloatArray) -> FloatArray:
    """(..., 3) the bending direction a relaxed elbow takes for upper-arm directions u.

    The component of "forward and down" orthogonal to u: forward for a hanging arm, down
    for an arm pointing forward, forward-down for one raised sideways (robot axes).
    """
    d = np.broadcast_to(NATURAL_BEND_ROBOT, upper_arm.shape)
    return unit(d - np.sum(d * upper_arm, axis=-1, keepdims=True) * upper_arm)


def blended_bend(arm: ArmGeometry) -> FloatArray:
    """(..., 3) bending-direction target: the observed b where it is observable, blending
    into :func:`natural_bend` as the arm straightens (weight ``arm.bend_weight``).

    A nearly straight arm leaves the upper-arm twist undetermined by the observation (its
    bend direction is noise); the natural bend resolves it the same way on every frame
    instead of letting the twist follow the noise.
    """
    w = arm.bend_weight[..., None]
    return unit(w * arm.bend_dir + (1.0 - w) * natural_bend(arm.upper_arm))


def palm_frames(hands: FloatArray) -> FloatArray:
    """Palm frames (..., 3, 3) from (..., 21, 3) landmarks; columns are the axes.

    x: wrist -> middle MCP (forward); y: index MCP -> little MCP, orthogonalised
    against x (lateral); z = x × y (normal). The frame is in the landmarks' axes.
    """
    wrist = hands[..., HAND_WRIST, :]
    x = unit(hands[..., HAND_MIDDLE[0], :] - wrist)
    lateral = hands[..., HAND_LITTLE[0], :] - hands[..., HAND_INDEX[0], :]
    y = unit(lateral - np.sum(lateral * x, axis=-1, keepdims=True) * x)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)


class BilateralRelation(NamedTuple):
    relation: FloatArray  # (T, 2) [r_x, r_y]: |Δlateral|/d and Δheight/d, Δ = right - left
    lateral_sign: FloatArray  # (T,) sign of (right - left) lateral offset (robot y)


def bilateral_relation(
    shoulder_robot: FloatArray, wrist_robot: FloatArray, *, height_bound: float | None = None
) -> BilateralRelation:
    """Eq. (7) in the frontal plane of robot axes (y lateral, z up) from (T, H, 3) positions.

    The paper's image-space r_y (y down) becomes Δheight with "up" positive here; robot and
    human use this same convention. ``height_bound`` clips r_y (the paper bounds it so 2-D
    scale variation cannot dominate the 3-D arm configuration).
    """
    d = np.linalg.norm(shoulder_robot[:, LEFT, 1:] - shoulder_robot[:, RIGHT, 1:], axis=-1)
    d = np.maximum(d, EPS_LENGTH)
    delta = wrist_robot[:, RIGHT] - wrist_robot[:, LEFT]
    rx = np.abs(delta[:, 1]) / d
    ry = delta[:, 2] / d
    if height_bound is not None:
        ry = np.clip(ry, -height_bound, height_bound)
    return BilateralRelation(np.stack([rx, ry], axis=-1), np.sign(delta[:, 1]))


def image_plane(points_camera: FloatArray) -> FloatArray:
    """Camera-frame points (..., 3) slid along their viewing rays to unit depth: their
    normalised image coordinates (x/z, y/z, 1). Pixel positions differ from these only by
    the intrinsics, which cancel in every ratio of eq. (7). Points at or behind the
    camera (z ≤ 0) give NaN."""
    p = np.asarray(points_camera, dtype=np.float64)
    z = p[..., 2:3]
    return p / np.where(z > EPS_LENGTH, z, np.nan)


def image_bilateral_relation(
    shoulder_camera: FloatArray, wrist_camera: FloatArray, *, height_bound: float | None = None
) -> BilateralRelation:
    """Eq. (7) as the paper defines it for the human: from the 2-D image positions of the
    shoulders and wrists (T, H, 3 camera-frame points, projected), in the same robot-axis
    convention as :func:`bilateral_relation` (lateral, height up positive).

    The image relation is what the viewer sees. It differs from the 3-D frontal-plane
    relation by perspective: a wrist nearer the camera than the other appears farther
    from the image centre, so two wrists at one height in 3-D can have a clear order in
    the image, and independent per-arm direction fitting does not reproduce it.
    """
    return bilateral_relation(
        camera_to_robot(image_plane(shoulder_camera)),
        camera_to_robot(image_plane(wrist_camera)),
        height_bound=height_bound,
    )


def rotation_angle_deg(Ra: FloatArray, Rb: FloatArray) -> FloatArray:
    """Geodesic angle between rotations (..., 3, 3) [deg]."""
    rel = np.swapaxes(Ra, -1, -2) @ Rb
    c = (np.trace(rel, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.rad2deg(np.arccos(np.clip(c, -1.0, 1.0)))


def angle_between_deg(a: FloatArray, b: FloatArray) -> FloatArray:
    """Angle between (..., 3) vectors [deg]."""
    c = np.sum(unit(a) * unit(b), axis=-1)
    return np.rad2deg(np.arccos(np.clip(c, -1.0, 1.0)))


HANGING_DIRECTION_ROBOT = np.array([0.0, 0.0, -1.0])  # a relaxed forearm points down


def active_arms(forearm_robot: FloatArray, valid: np.ndarray, threshold_deg: float) -> np.ndarray:
    """(T, H) bool: arms whose forearm leaves the hanging direction by > threshold anywhere.

    Activity is a sequence-level property (the paper solves the active arm of a
    unilateral sequence and holds the complementary arm at its reference), broadcast
    over frames.
    """
    deviation = angle_between_deg(
        forearm_robot, np.broadcast_to(HANGING_DIRECTION_ROBOT, forearm_robot.shape)
    )
    deviation = np.where(valid[:, None], deviation, 0.0)
    per_side = np.max(deviation, axis=0, initial=0.0) > threshold_deg  # (H,)
    return np.broadcast_to(per_side, (forearm_robot.shape[0], forearm_robot.shape[1])).copy()


def raised_arms(forearm_robot: FloatArray, threshold_deg: float) -> np.ndarray:
    """(T, H) bool: per frame, the forearm leaves the hanging direction by > threshold.

    Bilateral wrist relations are evaluated where both arms are raised: between the
    resting arms (hands at the thighs) the height order is noise, and a hanging arm can
    barely change its wrist height (the vertical Jacobian vanishes at full extension).
    """
    deviation = angle_between_deg(
        forearm_robot, np.broadcast_to(HANGING_DIRECTION_ROBOT, forearm_robot.shape)
    )
    return np.asarray(deviation > threshold_deg, dtype=bool)
