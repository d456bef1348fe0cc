"""Calibrated prototypes: every state is recognised on hands of two different hand models."""

from __future__ import annotations

import numpy as np
import pytest

from retarget_framework.errors import ConfigError
from retarget_plugins.hands.features import FEATURE_NAMES, hand_features
from retarget_plugins.hands.prototypes import (
    CANONICAL_POSES,
    RIG_CANONICAL_POSES,
    STATES,
    PrototypeClassifier,
    apply_overrides,
    calibrate,
    calibrated_prototypes,
    finger_angle_hand,
    rig_forward,
)
from retarget_plugins.observers.demo.sequences import HANDSHAPES, STATE_OF_SHAPE
from retarget_plugins.observers.demo.skeleton import HandDimensions, hand_landmarks_local

SAMPLES = 100
POSE_NOISE_RAD = np.deg2rad(6.0)  # finger-DoF noise of the test hands
MIN_RECALL = 0.95
# Another hand model's hands (the demo skeleton: other proportions, another thumb
# parameterisation) sit further from the prototypes; its "four" thumb, folded flat
# across the palm, is the hardest.
MIN_RECALL_OTHER_MODEL = 0.9


def _classifier() -> PrototypeClassifier:
    return PrototypeClassifier(calibrated_prototypes(), STATES)


def _recall(landmarks: np.ndarray, state: str) -> float:
    labels = _classifier().classify(hand_features(landmarks[:, None]).values[:, 0])
    return float(np.mean(np.asarray(labels) == state))


@pytest.mark.parametrize("state", STATES)
def test_calibration_hand_poses_are_classified_as_their_state(
    state: str, rng: np.random.Generator
) -> None:
    # Fresh noisy poses and hand sizes (not the calibration draw).
    pose = CANONICAL_POSES[state]
    angles = pose + POSE_NOISE_RAD * rng.standard_normal((SAMPLES, pose.size))
    hands = finger_angle_hand(angles, scale=rng.uniform(0.8, 1.25, SAMPLES))
    assert _recall(hands, state) >= MIN_RECALL


@pytest.mark.parametrize("state", STATES)
def test_rig_hand_poses_are_classified_as_their_state(state: str, rng: np.random.Generator) -> None:
    # Hands the human model (the rig) generates for the state, with DoF, size, bone-length
    # and landmark noise (fresh draws, not the calibration's).
    pose = RIG_CANONICAL_POSES[state]
    angles = pose + POSE_NOISE_RAD * rng.standard_normal((SAMPLES, pose.size))
    assert _recall(rig_forward(angles, rng), state) >= MIN_RECALL


@pytest.mark.parametrize("shape", sorted(HANDSHAPES))
def test_demo_skeleton_hands_are_classified_as_their_state(
    shape: str, rng: np.random.Generator
) -> None:
    # The demo's hands come from another hand model (other proportions, another thumb).
    pose = HANDSHAPES[shape]
    angles = pose + POSE_NOISE_RAD * rng.standard_normal((SAMPLES, pose.size))
    hands = hand_landmarks_local(angles, HandDimensions())
    assert _recall(hands, STATE_OF_SHAPE[shape]) >= MIN_RECALL_OTHER_MODEL


def test_calibration_is_deterministic() -> None:
    a, b = calibrate(samples=50), calibrate(samples=50)
    for state in STATES:
        np.testing.assert_array_equal(a[state].mean, b[state].mean)
        np.testing.assert_array_equal(a[state].cov, b[state].cov)


def test_overrides_replace_means_and_rescale_spreads() -> None:
    base = calibrated_prototypes()
    out = apply_overrides(
        base, {"fist": {"mean": {"thumb_flexion": 0.5}, "std": {"index_flexion": 0.4}}}
    )
    i, j = FEATURE_NAMES.index("thumb_flexion"), FEATURE_NAMES.index("index_flexion")
    assert out["fist"].mean[i] == 0.5
    assert out["fist"].std[j] == pytest.approx(0.4)
    others = [k for k in range(len(FEATURE_NAMES)) if k != j]
    np.testing.assert_allclose(out["fist"].std[others], base["fist"].std[others])
    assert out["open"] is base["open"]


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"flat": {"mean": {}}}, "unknown state 'flat'"),
        ({"fist": {"mean": {"pinky_curl": 1.0}}}, "unknown feature 'pinky_curl'"),
        ({"fist": {"std": {"index_flexion": 0.0}}}, "> 0"),
        ({"fist": {"variance": {}}}, "'mean' and/or 'std'"),
    ],
)
def test_bad_overrides_name_what_is_valid(overrides: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        apply_overrides(calibrated_prototypes(), overrides)
