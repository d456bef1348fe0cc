"""SO(3) helpers: projection, temporal smoothing, the geodesic L1 median."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from retarget_framework.geometry import rotation_angle_deg
from retarget_framework.rotations import (
    bridge_rotation_gaps,
    nearest_rotation,
    rotation_median,
    smooth_rotations,
)


def test_nearest_rotation_recovers_a_perturbed_rotation(rng: np.random.Generator) -> None:
    R = Rotation.random(50, random_state=4).as_matrix()
    noisy = R + 1e-3 * rng.standard_normal(R.shape)
    P = nearest_rotation(noisy)
    np.testing.assert_allclose(
        P @ np.swapaxes(P, -1, -2), np.broadcast_to(np.eye(3), P.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(P), 1.0, atol=1e-12)
    assert rotation_angle_deg(P, R).max() < 0.2
    # A reflection's nearest rotation has det +1 (the sign fix), not -1.
    assert np.linalg.det(nearest_rotation(np.diag([1.0, 1.0, -1.0]))) == pytest.approx(1.0)


def test_smoothing_a_constant_rotation_keeps_it_and_skips_bad_frames() -> None:
    R = np.broadcast_to(Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix(), (20, 3, 3)).copy()
    R[7] = np.nan
    out = smooth_rotations(R, 2.0)
    np.testing.assert_allclose(out[np.arange(20) != 7], R[np.arange(20) != 7], atol=1e-12)
    assert np.isnan(out[7]).all()


def test_smoothing_reduces_jitter_about_a_slow_rotation(rng: np.random.Generator) -> None:
    t = np.linspace(0.0, 1.0, 200)
    truth = Rotation.from_rotvec(np.stack([0.5 * t, 0.2 * t, 0 * t], axis=1)).as_matrix()
    jitter = Rotation.from_rotvec(np.deg2rad(3.0) * rng.standard_normal((200, 3))).as_matrix()
    noisy = truth @ jitter
    before = rotation_angle_deg(noisy, truth).mean()
    after = rotation_angle_deg(smooth_rotations(noisy, 2.0), truth).mean()
    assert after < 0.5 * before


def test_median_of_identical_rotations_is_that_rotation() -> None:
    R = Rotation.from_rotvec([0.1, 0.7, -0.4]).as_matrix()
    np.testing.assert_allclose(rotation_median(np.stack([R] * 5)), R, atol=1e-9)


def test_median_resists_a_minority_of_outliers(rng: np.random.Generator) -> None:
    centre = Rotation.from_rotvec([0.2, -0.3, 0.1]).as_matrix()
    inliers = (
        centre @ Rotation.from_rotvec(np.deg2rad(1.0) * rng.standard_normal((9, 3))).as_matrix()
    )
    outliers = centre @ Rotation.from_rotvec([[0.0, 0.0, np.pi / 2]] * 3).as_matrix()
    samples = np.concatenate([inliers, outliers])
    median = rotation_median(samples)
    mean = nearest_rotation(samples.sum(axis=0))
    assert rotation_angle_deg(median, centre) < 2.0
    assert rotation_angle_deg(mean, centre) > 15.0  # the chordal mean is pulled away


def test_median_of_two_symmetric_rotations_is_their_midpoint() -> None:
    a = Rotation.from_rotvec([0, 0, 0.4]).as_matrix()
    b = Rotation.from_rotvec([0, 0, -0.4]).as_matrix()
    np.testing.assert_allclose(rotation_median(np.stack([a, b])), np.eye(3), atol=1e-9)


def test_median_weights_and_errors() -> None:
    a = Rotation.from_rotvec([0, 0, 0.4]).as_matrix()
    b = Rotation.from_rotvec([0, 0, -0.4]).as_matrix()
    # A weight of 3 on one of two samples puts the L1 median on it.
    assert rotation_angle_deg(rotation_median(np.stack([a, b]), np.array([3.0, 1.0])), a) < 1e-4
    with pytest.raises(ValueError, match="at least one"):
        rotation_median(np.zeros((0, 3, 3)))
    with pytest.raises(ValueError, match="weights"):
        rotation_median(np.stack([a, b]), np.array([0.0, 0.0]))


def test_bridging_fills_short_interior_gaps_on_the_geodesic() -> None:
    # A rotation about z at 10°/frame, unseen in frames 0-1, 4-6, 10-19 (too long) and 25-.
    T = 28
    truth = Rotation.from_rotvec(np.outer(np.deg2rad(10.0 * np.arange(T)), [0, 0, 1])).as_matrix()
    seen = np.ones(T, dtype=bool)
    seen[[0, 1, 4, 5, 6, *range(10, 20), 25, 26, 27]] = False
    garbage = truth.copy()
    garbage[~seen] = np.eye(3)  # what a detector's hold would leave there
    bridged, filled = bridge_rotation_gaps(garbage, seen, max_gap_frames=5)
    np.testing.assert_array_equal(filled, seen | np.isin(np.arange(T), [4, 5, 6]))
    # The 3-frame gap lies on the rotation between its neighbours (here the truth itself).
    np.testing.assert_allclose(bridged[4:7], truth[4:7], atol=1e-12)
    # Seen frames, leading/trailing gaps and the long gap are untouched.
    untouched = ~np.isin(np.arange(T), [4, 5, 6])
    np.testing.assert_array_equal(bridged[untouched], garbage[untouched])
    # With max_gap_frames=0 nothing is filled.
    _, none = bridge_rotation_gaps(garbage, seen, max_gap_frames=0)
    np.testing.assert_array_equal(none, seen)
