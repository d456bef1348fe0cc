"""Geometric attributes: known analytic cases and invariances."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from retarget_framework.geometry import (
    active_arms,
    angle_between_deg,
    arm_geometry,
    bilateral_relation,
    camera_to_robot,
    palm_frames,
    project,
    rotation_angle_deg,
    unit,
)
from retarget_framework.types import R_CAMERA_TO_ROBOT


def test_camera_to_robot_axes() -> None:
    # camera x (right in the image) is the robot's lateral y; camera z (forward, away from
    # the camera) is the robot's -x; camera y (down) is the robot's -z.
    np.testing.assert_allclose(camera_to_robot(np.array([1.0, 0, 0])), [0, 1, 0])
    np.testing.assert_allclose(camera_to_robot(np.array([0, 1.0, 0])), [0, 0, -1])
    np.testing.assert_allclose(camera_to_robot(np.array([0, 0, 1.0])), [-1, 0, 0])
    assert np.isclose(np.linalg.det(R_CAMERA_TO_ROBOT), 1.0)


def test_arm_geometry_right_angle_elbow() -> None:
    shoulder = np.array([0.0, 0.0, 0.0])
    elbow = np.array([0.0, 0.0, -0.3])
    wrist = np.array([0.25, 0.0, -0.3])
    g = arm_geometry(shoulder, elbow, wrist)
    np.testing.assert_allclose(g.upper_arm, [0, 0, -1])
    np.testing.assert_allclose(g.forearm, [1, 0, 0])
    assert np.isclose(g.flexion_rad, np.pi / 2)
    np.testing.assert_allclose(g.bend_dir, [1, 0, 0])
    assert np.isclose(g.bend_weight, 1.0)


def test_bend_weight_vanishes_when_straight(rng: np.random.Generator) -> None:
    shoulder = np.zeros(3)
    elbow = np.array([0.0, 0.0, -0.3])
    angles = np.deg2rad(np.array([0.0, 2.0, 10.0, 30.0, 60.0]))
    wrist = elbow + 0.25 * np.stack([np.sin(angles), 0 * angles, -np.cos(angles)], axis=-1)
    g = arm_geometry(
        np.broadcast_to(shoulder, wrist.shape), np.broadcast_to(elbow, wrist.shape), wrist
    )
    np.testing.assert_allclose(np.rad2deg(g.flexion_rad), np.rad2deg(angles), atol=1e-9)
    assert g.bend_weight[0] == 0.0
    assert np.all(np.diff(g.bend_weight) >= 0) and g.bend_weight[-1] == 1.0


def test_arm_geometry_is_translation_and_scale_invariant(rng: np.random.Generator) -> None:
    s, e, w = rng.normal(size=(3, 10, 3))
    g1 = arm_geometry(s, e, w)
    offset, scale = rng.normal(size=3), 2.7
    g2 = arm_geometry(scale * s + offset, scale * e + offset, scale * w + offset)
    for a, b in zip(g1, g2, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)


def _hand(R: np.ndarray) -> np.ndarray:
    local = np.zeros((21, 3))
    local[5] = [0.09, -0.03, 0.0]  # index MCP
    local[9] = [0.095, 0.0, 0.0]  # middle MCP
    local[13] = [0.09, 0.02, 0.0]
    local[17] = [0.08, 0.04, 0.0]  # little MCP
    for i in range(21):
        if not local[i].any() and i:
            local[i] = local[(i - 1) // 4 * 4 + 1] * 1.3
    return local @ R.T + np.array([0.1, 0.2, 2.0])


def test_palm_frame_is_the_hand_rotation(rng: np.random.Generator) -> None:
    for R in Rotation.random(20, random_state=1).as_matrix():
        F = palm_frames(_hand(R))
        np.testing.assert_allclose(F @ F.T, np.eye(3), atol=1e-12)
        assert np.isclose(np.linalg.det(F), 1.0)
        np.testing.assert_allclose(F[:, 0], R[:, 0], atol=1e-12)  # forward along middle MCP


def test_bilateral_relation_known_values() -> None:
    shoulders = np.array([[[0, 0.2, 0.0], [0, -0.2, 0.0]]])  # robot axes, width 0.4
    wrists = np.array([[[0.3, 0.1, -0.1], [0.3, -0.1, 0.1]]])
    rel = bilateral_relation(shoulders, wrists)
    np.testing.assert_allclose(rel.relation, [[0.5, 0.5]])
    assert rel.lateral_sign[0] == -1.0
    bounded = bilateral_relation(shoulders, wrists * np.array([1, 1, 10]), height_bound=1.0)
    assert bounded.relation[0, 1] == 1.0


def test_rotation_and_vector_angles() -> None:
    R = Rotation.from_rotvec([0, 0, np.deg2rad(30)]).as_matrix()
    assert np.isclose(rotation_angle_deg(np.eye(3), R), 30.0)
    assert np.isclose(angle_between_deg(np.array([1.0, 0, 0]), np.array([0, 1.0, 0])), 90.0)


def test_active_arms_detects_the_raised_arm() -> None:
    T = 5
    forearm = np.zeros((T, 2, 3))
    forearm[..., 2] = -1.0
    forearm[3, 1] = [1.0, 0.0, 0.0]  # right forearm raised forward on one frame
    active = active_arms(forearm, np.ones(T, dtype=bool), threshold_deg=30.0)
    assert active.shape == (T, 2)
    assert not active[:, 0].any() and active[:, 1].all()
    assert not active_arms(forearm, np.arange(T) != 3, threshold_deg=30.0).any()


def test_projection_is_the_pinhole_and_undefined_behind_the_camera() -> None:
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    points = np.array([[0.1, 0.0, 1.0], [0.1, -0.2, 2.0], [0.1, 0.0, -1.0], [0.1, 0.0, 0.0]])
    uv = project(points, K)
    np.testing.assert_allclose(uv[:2], [[370.0, 240.0], [345.0, 190.0]])
    assert np.all(np.isnan(uv[2:]))
    # A caller's own depth threshold (the video sink draws nothing nearer than 1 mm).
    near = project(np.array([[0.0, 0.0, 5e-4], [0.0, 0.0, 2e-3]]), K, min_depth_m=1e-3)
    assert np.all(np.isnan(near[0])) and np.allclose(near[1], [320.0, 240.0])
    assert project(np.zeros((0, 3)), K).shape == (0, 2)


def test_unit_normalises_and_says_where_a_direction_is_undefined() -> None:
    v = np.array([[3.0, 0.0, 4.0], [0.0, 0.0, 0.0], [np.nan, 1.0, 0.0], [1e-5, 0.0, 0.0]])
    out = unit(v)
    np.testing.assert_allclose(out[0], [0.6, 0.0, 0.8])
    np.testing.assert_array_equal(out[1:3], 0.0)  # zero and non-finite: the zero vector
    np.testing.assert_allclose(out[3], [1.0, 0.0, 0.0])  # short but above 1e-9
    nan = unit(v, min_norm=1e-4, undefined=np.nan)
    np.testing.assert_allclose(nan[0], [0.6, 0.0, 0.8])
    assert np.all(np.isnan(nan[1:])), "zero, non-finite and shorter than min_norm"
    np.testing.assert_allclose(unit(v.T, axis=0)[:, 0], [0.6, 0.0, 0.8])
