"""Temporal helpers: gap bridging, eq. 3 normalisation and the round-trip detector."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from retarget_framework.temporal import (
    ROUNDTRIP_JUMP,
    bridge_gaps,
    hand_depth_valid,
    normalised_local_hands,
    roundtrip_outliers,
)
from retarget_plugins.observers.demo.skeleton import HandDimensions, hand_landmarks_local

T = 40
WRIST_CAMERA = np.array([0.1, 0.0, 2.0])  # [m]


def _hand() -> np.ndarray:
    """(21, 3) a relaxed hand in its own frame [m]."""
    return hand_landmarks_local(np.zeros((1, 20)), HandDimensions())[0]


def _trajectory(rng: np.random.Generator, speed_rad: float = 0.01) -> np.ndarray:
    """(T, 2, 21, 3) hands turning slowly about a random axis, wrists drifting."""
    axis = rng.standard_normal(3)
    axis /= np.linalg.norm(axis)
    R = Rotation.from_rotvec(np.outer(np.arange(T) * speed_rad, axis)).as_matrix()
    local = np.einsum("tij,kj->tki", R, _hand())
    wrists = WRIST_CAMERA + 0.002 * np.arange(T)[:, None] * np.array([1.0, 0.0, 0.0])
    one = wrists[:, None] + local
    return np.stack([one, one + np.array([-0.3, 0.0, 0.0])], axis=1)


def _rotate(hand: np.ndarray, angle_deg: float, axis: np.ndarray) -> np.ndarray:
    R = Rotation.from_rotvec(np.deg2rad(angle_deg) * axis / np.linalg.norm(axis)).as_matrix()
    return hand[:1] + (hand - hand[:1]) @ R.T


def test_bridge_gaps_interpolates_interior_and_holds_ends() -> None:
    v = np.array([[np.nan], [1.0], [np.nan], [np.nan], [4.0], [np.nan]])
    filled, spans = bridge_gaps(v)
    np.testing.assert_allclose(filled[:, 0], [1, 1, 2, 3, 4, 4])
    assert spans == [(0, 0), (2, 3), (5, 5)]
    assert bridge_gaps(np.full((3, 2), np.nan))[1] is None


def test_normalised_local_hands_remove_translation_and_scale(rng: np.random.Generator) -> None:
    hand = _hand()
    moved = 1.7 * hand + rng.standard_normal(3)
    np.testing.assert_allclose(normalised_local_hands(moved), normalised_local_hands(hand))
    mcp = np.linalg.norm(normalised_local_hands(hand)[[5, 9, 13, 17]], axis=-1)
    assert mcp.mean() == pytest.approx(1.0)


def test_smooth_motion_has_no_outliers(rng: np.random.Generator) -> None:
    assert not roundtrip_outliers(_trajectory(rng)).any()


@pytest.mark.parametrize("span", [1, 2, 3])
def test_transient_departure_is_found_exactly(span: int, rng: np.random.Generator) -> None:
    hands = _trajectory(rng)
    start = 17
    for t in range(start, start + span):
        hands[t, 1] = _rotate(hands[t, 1], 90.0, np.array([0.0, 1.0, 0.3]))
    found = roundtrip_outliers(hands)
    expected = np.zeros((T, 2), dtype=bool)
    expected[start : start + span, 1] = True
    np.testing.assert_array_equal(found, expected)


def test_fast_motion_passing_through_is_not_a_round_trip(rng: np.random.Generator) -> None:
    # Steps larger than the jump threshold, all in one direction: no reversal.
    hands = _trajectory(rng, speed_rad=0.5)
    step = np.linalg.norm(
        normalised_local_hands(hands[11, 0]) - normalised_local_hands(hands[10, 0]), axis=-1
    ).mean()
    assert step > ROUNDTRIP_JUMP
    assert not roundtrip_outliers(hands).any()


def test_low_confidence_makes_a_small_departure_an_outlier(rng: np.random.Generator) -> None:
    hands = _trajectory(rng)
    t = 20
    hands[t, 0] = _rotate(hands[t, 0], 12.0, np.array([0.0, 0.0, 1.0]))
    d = np.linalg.norm(
        normalised_local_hands(hands[t, 0]) - normalised_local_hands(hands[t - 1, 0]), axis=-1
    ).mean()
    assert 0.6 * ROUNDTRIP_JUMP < d < ROUNDTRIP_JUMP  # between the two thresholds
    assert not roundtrip_outliers(hands).any()
    conf = np.ones((T, 2))
    conf[t, 0] = 0.2
    found = roundtrip_outliers(hands, conf)
    assert found[t, 0] and found.sum() == 1


def test_a_hand_behind_the_camera_is_an_outlier(rng: np.random.Generator) -> None:
    hands = _trajectory(rng)
    hands[25, 0, :, 2] = -0.5
    assert not hand_depth_valid(hands)[25, 0]
    found = roundtrip_outliers(hands)
    assert found[25, 0] and found.sum() == 1
