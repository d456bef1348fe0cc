"""The video observer's camera geometry with known answers: placement in the camera,
similarity alignment, hand assignment with mirrored labels, default intrinsics."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from retarget_framework.geometry import project
from retarget_framework.types import LEFT, RIGHT
from retarget_plugins.observers.video.geometry import (
    assign_hands,
    default_intrinsics,
    place_in_camera,
    similarity_align,
)

PLACE_TOL_M = 1e-6  # noise-free placement is exact up to the solver's conditioning
ALIGN_TOL = 1e-9


def test_place_in_camera_recovers_the_root_translation(rng: np.random.Generator) -> None:
    K = default_intrinsics(640, 480)
    T, P = 5, 12
    local = rng.normal(scale=0.3, size=(T, P, 3))
    truth = np.column_stack(
        [rng.uniform(-0.5, 0.5, T), rng.uniform(-0.3, 0.3, T), [2, 3, 4, 2.5, 1.5]]
    )
    pixels = project(local + truth[:, None], K)
    weight = rng.uniform(0.5, 1.0, (T, P))
    weight[0, :3] = 0.0  # ignored points must not matter
    pixels[0, :3] = 1e4
    t, rms = place_in_camera(local, pixels, weight, K)
    np.testing.assert_allclose(t, truth, atol=PLACE_TOL_M)
    assert np.all(rms < 1e-6)


def test_place_in_camera_refuses_frames_with_too_few_points(rng: np.random.Generator) -> None:
    K = default_intrinsics(640, 480)
    local = rng.normal(size=(1, 4, 3))
    pixels = project(local + np.array([0.0, 0.0, 3.0]), K)
    t, rms = place_in_camera(local, pixels, np.array([[1.0, 1.0, 0.0, 0.0]]), K)
    assert np.isnan(t).all() and np.isnan(rms).all()


def test_similarity_align_recovers_rotation_and_scale(rng: np.random.Generator) -> None:
    R_true = Rotation.random(4, random_state=1).as_matrix()
    src = rng.normal(size=(4, 21, 3))
    dst = 250.0 * np.einsum("nij,npj->npi", R_true, src) + rng.normal(size=(4, 1, 3))
    R, s = similarity_align(src, dst)
    np.testing.assert_allclose(R, R_true, atol=ALIGN_TOL)
    np.testing.assert_allclose(s, 250.0, rtol=1e-9)
    # A mirrored target still gets a proper rotation (never a reflection).
    R_m, _ = similarity_align(src, dst * [-1.0, 1.0, 1.0])
    np.testing.assert_allclose(np.linalg.det(R_m), 1.0)


def test_hands_are_assigned_by_geometry_even_when_labels_are_mirrored() -> None:
    # Body wrists: the person's left wrist on the image right (person faces the camera).
    body_wrists = np.array([[[400.0, 300.0], [200.0, 300.0]]] * 3)  # (T, side, xy)
    det = np.array(
        [
            [[205.0, 310.0], [395.0, 290.0]],  # near right wrist, near left wrist
            [[398.0, 305.0], [900.0, 900.0]],  # near left wrist; a far false detection
            [[300.0, 300.0], [0.0, 0.0]],
        ]
    )
    present = np.array([[True, True], [True, True], [True, False]])
    # Labels mirrored on purpose: they claim the opposite of the geometry in frame 0.
    labels = np.array([[LEFT, RIGHT], [RIGHT, LEFT], [LEFT, RIGHT]])
    body = np.array([True, True, False])
    gate = np.full(3, 150.0)
    side = assign_hands(det, present, labels, body_wrists, body, gate)
    np.testing.assert_array_equal(side[0], [RIGHT, LEFT])  # geometry, not the labels
    np.testing.assert_array_equal(side[1], [LEFT, -1])  # far detection dropped
    np.testing.assert_array_equal(side[2], [LEFT, -1])  # no body: the label decides


def test_without_a_body_two_claims_of_one_side_keep_the_one_continuing_it() -> None:
    """hand_open_close.mp4's frames 175-183: MediaPipe's most confident detection is a
    false 10-px hand at the image's bottom edge, the real hand the second; both are
    labelled right."""
    det = np.array(
        [
            [[790.0, 400.0], [0.0, 0.0]],  # the real hand alone
            [[866.0, 678.0], [788.0, 401.0]],  # false first, real second
            [[787.0, 400.0], [0.0, 0.0]],
        ]
    )
    present = np.array([[True, False], [True, True], [True, False]])
    labels = np.full((3, 2), RIGHT)
    no_body = np.zeros(3, dtype=bool)
    wrists = np.full((3, 2, 2), np.nan)
    side = assign_hands(det, present, labels, wrists, no_body, np.full(3, 8.0))
    np.testing.assert_array_equal(side, [[RIGHT, -1], [-1, RIGHT], [RIGHT, -1]])
    # With no earlier hand on that side, MediaPipe's most confident detection is kept.
    first = assign_hands(det[1:], present[1:], labels[1:], wrists[1:], no_body[1:], np.full(2, 8.0))
    np.testing.assert_array_equal(first[0], [RIGHT, -1])


def test_default_intrinsics_and_override() -> None:
    K = default_intrinsics(1280, 720)
    assert K[0, 0] == pytest.approx(np.hypot(1280, 720)) and tuple(K[:2, 2]) == (640, 360)
    assert default_intrinsics(1280, 720, 1000.0)[1, 1] == 1000.0
