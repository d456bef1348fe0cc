"""Hand features: invariances and known values on analytic hands."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from retarget_plugins.hands.features import FEATURE_NAMES, N_FEATURES, hand_features
from retarget_plugins.hands.prototypes import CANONICAL_POSES, finger_angle_hand

INVARIANCE_TOL = 1e-9


def _hands() -> np.ndarray:
    """(8, 21, 3) the canonical hand of every state."""
    return finger_angle_hand(np.stack(list(CANONICAL_POSES.values())))


def test_features_ignore_size_rotation_position_and_mirroring(rng: np.random.Generator) -> None:
    hands = _hands()
    base = hand_features(hands[:, None]).values
    R = Rotation.random(len(hands), random_state=1).as_matrix()
    moved = 1.7 * np.einsum("nij,nkj->nki", R, hands) + rng.normal(size=(len(hands), 1, 3))
    mirrored = hands * np.array([1.0, -1.0, 1.0])  # a left hand
    np.testing.assert_allclose(hand_features(moved[:, None]).values, base, atol=INVARIANCE_TOL)
    np.testing.assert_allclose(hand_features(mirrored[:, None]).values, base, atol=INVARIANCE_TOL)


def test_straight_and_curled_fingers_have_their_analytic_flexion() -> None:
    # Fingers straight along the distal axis (no splay): flexion 0; curled 85+100+60 deg.
    angles = np.zeros((2, 20))
    angles[1, [1, 5, 9, 13]] = np.deg2rad(85.0)
    angles[1, [2, 6, 10, 14]] = np.deg2rad(100.0)
    angles[1, [3, 7, 11, 15]] = np.deg2rad(60.0)
    values = hand_features(finger_angle_hand(angles)[:, None]).values[:, 0]
    flexion = [FEATURE_NAMES.index(f"{f}_flexion") for f in ("index", "middle", "ring", "little")]
    # The distal axis (wrist -> middle MCP) is not exactly every metacarpal's direction;
    # the palm arch tilts the border fingers by a few degrees.
    np.testing.assert_allclose(values[0, flexion], 0.0, atol=np.deg2rad(6.0))
    np.testing.assert_allclose(values[1, flexion], np.deg2rad(245.0), atol=np.deg2rad(6.0))


def test_unseen_and_degenerate_hands_have_zero_confidence() -> None:
    hands = np.repeat(_hands()[:1, None], 4, axis=0)  # (4, 1, 21, 3)
    hands[1] = np.nan
    hands[2] = 0.0  # collapsed detection
    valid = np.array([[True], [True], [True], [False]])
    feats = hand_features(hands, valid)
    assert feats.values.shape == (4, 1, N_FEATURES)
    np.testing.assert_allclose(feats.confidence[:, 0], [1.0, 0.0, 0.0, 0.0])
    assert np.all(np.isfinite(feats.values))


def test_stretched_bones_lower_the_confidence() -> None:
    hands = np.repeat(_hands()[:1, None], 3, axis=0)
    hands[2, 0, 8] += 0.5 * (hands[2, 0, 8] - hands[2, 0, 7])  # index tip bone +50 %
    confidence = hand_features(hands).confidence[:, 0]
    assert confidence[0] == pytest.approx(1.0)
    assert confidence[2] == pytest.approx(np.exp(-0.5 * (0.5 / 0.25) ** 2), rel=1e-6)
