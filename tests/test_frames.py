"""The person's and the robot's torso frames, and the camera -> robot maps built on them."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from retarget_framework.errors import ConfigError
from retarget_framework.frames import (
    apply,
    apply_rotations,
    human_bilateral_relation,
    person_to_robot,
    person_torso_frames,
    robot_torso_frame,
    target_frame,
)
from retarget_framework.geometry import angle_between_deg, rotation_angle_deg
from retarget_framework.types import R_CAMERA_TO_ROBOT

# A body in its own frame (x forward, y left, z up) [m]: shoulders, hips, a left elbow.
SHOULDERS_BODY = np.array([[0.0, 0.19, 0.0], [0.0, -0.19, 0.0]])
HIPS_BODY = np.array([[0.0, 0.10, -0.5], [0.0, -0.10, -0.5]])
ELBOW_BODY = np.array([0.15, 0.25, -0.22])
ORIGIN_CAMERA = np.array([0.1, -0.2, 2.5])


def _to_camera(points_body: np.ndarray, R_body: np.ndarray) -> np.ndarray:
    """Body-frame points -> camera for a body rotated by R_body (in body axes)."""
    return (points_body @ R_body.T) @ R_CAMERA_TO_ROBOT + ORIGIN_CAMERA


def _turned(yaw_deg: np.ndarray, pitch_deg: float = 0.0) -> np.ndarray:
    return Rotation.from_euler(
        "ZY", np.stack([yaw_deg, np.full_like(yaw_deg, pitch_deg)], 1), degrees=True
    ).as_matrix()


def _body(R_body: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    sh = np.stack([_to_camera(SHOULDERS_BODY, R) for R in R_body])
    hips = np.stack([_to_camera(HIPS_BODY, R) for R in R_body])
    elbow = np.stack([_to_camera(ELBOW_BODY[None], R)[0] for R in R_body])
    return sh, hips, elbow


def test_torso_frame_recovers_the_body_rotation() -> None:
    R_body = _turned(np.array([-40.0, 0.0, 25.0, 45.0]), pitch_deg=20.0)
    sh, hips, _ = _body(R_body)
    frames = person_torso_frames(sh, hips)
    expected = R_CAMERA_TO_ROBOT.T @ R_body  # body axes in camera coordinates
    assert rotation_angle_deg(frames.rotation_camera, expected).max() < 1e-5
    assert frames.spine_seen.all() and not frames.fallback.any()


def test_arm_direction_in_the_torso_frame_does_not_turn_with_the_person() -> None:
    R_body = _turned(np.linspace(-45.0, 45.0, 7), pitch_deg=15.0)
    sh, hips, elbow = _body(R_body)
    A = person_to_robot(person_torso_frames(sh, hips).rotation_camera, np.eye(3))
    upper = apply(A, elbow - sh[:, 0])
    expected = np.broadcast_to(ELBOW_BODY - SHOULDERS_BODY[0], upper.shape)
    assert angle_between_deg(upper, expected).max() < 1e-5
    # Camera mode keeps the turn: the same direction spreads over the 90° of yaw.
    camera = apply(np.broadcast_to(R_CAMERA_TO_ROBOT, A.shape), elbow - sh[:, 0])
    assert angle_between_deg(camera, expected).max() > 25.0


def test_a_shrug_does_not_tilt_the_frame() -> None:
    R_body = _turned(np.zeros(2))
    sh, hips, _ = _body(R_body)
    sh[1, 0] += np.array([0.0, -0.05, 0.0])  # left shoulder 5 cm up (camera y is down)
    frames = person_torso_frames(sh, hips).rotation_camera
    assert rotation_angle_deg(frames[0], frames[1]) < 1e-5


def test_without_hips_the_spine_is_the_camera_vertical_and_yaw_is_kept() -> None:
    R_body = _turned(np.array([30.0]), pitch_deg=20.0)
    sh, _, _ = _body(R_body)
    frames = person_torso_frames(sh, None)
    assert not frames.spine_seen.any()
    up = frames.rotation_camera[0][:, 2]
    np.testing.assert_allclose(up, [0.0, -1.0, 0.0], atol=1e-12)
    # The lean is lost, the turn is not: the forward axis is the body's, made horizontal.
    yaw_only = R_CAMERA_TO_ROBOT.T @ _turned(np.array([30.0]))[0]
    assert rotation_angle_deg(frames.rotation_camera[0], yaw_only) < 1e-5


def test_hips_seen_in_some_frames_bridge_the_others() -> None:
    R_body = _turned(np.zeros(5), pitch_deg=20.0)
    sh, hips, _ = _body(R_body)
    hips[1:4] = np.nan
    frames = person_torso_frames(sh, hips)
    np.testing.assert_array_equal(frames.spine_seen, [True, False, False, False, True])
    expected = R_CAMERA_TO_ROBOT.T @ R_body
    assert rotation_angle_deg(frames.rotation_camera, expected).max() < 1e-5


def test_undefined_frames_fall_back_to_camera_axes() -> None:
    R_body = _turned(np.zeros(3))
    sh, hips, _ = _body(R_body)
    sh[1] = np.nan
    frames = person_torso_frames(sh, hips)
    np.testing.assert_array_equal(frames.fallback, [False, True, False])
    np.testing.assert_allclose(frames.rotation_camera[1], R_CAMERA_TO_ROBOT.T)
    tf = target_frame(sh, hips, SHOULDERS_BODY, "torso")
    assert any("undefined on 1 frame(s) (1;" in n for n in tf.notes)


def test_smoothing_keeps_a_held_turn_and_damps_jitter(rng: np.random.Generator) -> None:
    R_body = _turned(np.full(60, 30.0))
    sh, hips, _ = _body(R_body)
    noisy = sh + 0.01 * rng.standard_normal(sh.shape)
    raw = person_torso_frames(noisy, hips).rotation_camera
    smooth = person_torso_frames(noisy, hips, smoothing_frames=2.0).rotation_camera
    expected = R_CAMERA_TO_ROBOT.T @ R_body
    assert (
        rotation_angle_deg(smooth, expected).mean() < 0.6 * rotation_angle_deg(raw, expected).mean()
    )


def test_robot_torso_frame(haier) -> None:
    torso = robot_torso_frame(haier.reference_features.shoulder)
    np.testing.assert_allclose(torso @ torso.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(torso[:, 2], [0.0, 0.0, 1.0])
    # A robot whose base is turned by 90° about its vertical: its torso frame turns too.
    Rz = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    turned = robot_torso_frame(SHOULDERS_BODY @ Rz.T)
    np.testing.assert_allclose(turned, Rz, atol=1e-12)


def test_camera_frame_on_the_s01_is_the_papers_axes(haier) -> None:
    sh, hips, _ = _body(_turned(np.array([0.0, 30.0])))
    tf = target_frame(sh, hips, haier.reference_features.shoulder, "camera")
    np.testing.assert_allclose(
        tf.camera_to_robot, np.broadcast_to(R_CAMERA_TO_ROBOT, (2, 3, 3)), atol=1e-9
    )
    assert tf.torso is None and "camera axes" in tf.describe()
    with pytest.raises(ConfigError, match="valid: 'camera', 'torso'"):
        target_frame(sh, hips, haier.reference_features.shoulder, "world")


def test_palm_frames_map_with_the_torso() -> None:
    R_body = _turned(np.array([0.0, 40.0]))
    sh, hips, _ = _body(R_body)
    palm_body = Rotation.from_rotvec([0.3, 0.2, -0.1]).as_matrix()
    palm_camera = np.stack([R_CAMERA_TO_ROBOT.T @ R @ palm_body for R in R_body])
    A = person_to_robot(person_torso_frames(sh, hips).rotation_camera, np.eye(3))
    mapped = apply_rotations(A, palm_camera)
    assert rotation_angle_deg(mapped, np.broadcast_to(palm_body, mapped.shape)).max() < 1e-5


def test_bilateral_relation_in_the_torso_frame_ignores_a_turn() -> None:
    R_body = _turned(np.array([0.0, 45.0]))
    sh, hips, _ = _body(R_body)
    wrists_body = np.array([[0.3, 0.1, -0.05], [0.3, -0.1, 0.05]])
    wrists = np.stack([_to_camera(wrists_body, R) for R in R_body])
    A = person_to_robot(person_torso_frames(sh, hips).rotation_camera, np.eye(3))
    torso = human_bilateral_relation(sh, wrists, "torso", A).relation
    np.testing.assert_allclose(torso[0], [0.2 / 0.38, 0.1 / 0.38], atol=1e-12)
    np.testing.assert_allclose(torso[1], torso[0], atol=1e-12)
    # In the image the turned separation is foreshortened.
    image = human_bilateral_relation(sh, wrists, "camera", A).relation
    assert abs(image[1, 0] - image[0, 0]) > 0.05
