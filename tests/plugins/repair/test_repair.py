"""``roundtrip`` repair: injected parameter-space artifacts are found and undone through
the human model; motions without parameters are repaired in landmark space."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from retarget_framework.errors import ConfigError
from retarget_framework.types import HumanMotion
from retarget_plugins.human.rig.model import RigHumanModel
from retarget_plugins.observers.demo import DemoObserver
from retarget_plugins.reconstruction.framewise import Framewise
from retarget_plugins.reconstruction.unified.reconstructor import Unified
from retarget_plugins.reconstruction.unified.results import regenerate
from retarget_plugins.repair.roundtrip import (
    DISTAL_ARM_DOFS,
    INTERPOLATED,
    NoRepair,
    RoundTrip,
    detect,
    interpolation_anchors,
)

SEQUENCE = "thank_you"
# (frame, side): one single and one 2-frame span, both where the hand holds still (a fast
# motion passing through is by design no round trip: the anchors around frames 41-42
# disagree since the reconstruction follows the sign's fast hand turn there).
ARTIFACTS = ((20, 0), (33, 1), (34, 1))
REPAIR_TOL_M = 0.01  # [m] repaired hand vs the clean one (interpolated across 1-2 frames)


@pytest.fixture(scope="module")
def clean() -> HumanMotion:
    obs = DemoObserver(sequence=SEQUENCE, fps=15.0, perception="exact").observe(SEQUENCE)
    return Unified(RigHumanModel()).reconstruct(obs)


def _with_artifacts(motion: HumanMotion) -> HumanMotion:
    """The clean motion with hand blocks and wrist angles thrown off at ARTIFACTS."""
    params = {k: v.copy() for k, v in motion.params.items()}
    for t, side in ARTIFACTS:
        params["hands"][t, side] = -params["hands"][t, side]  # every joint turned round
        params["arms"][t, side, 8] += 1.2  # wrist extension
        params["arms"][t, side, 7] -= 1.0  # forearm twist
    lm = regenerate(RigHumanModel(), params, motion.model_state)
    return dataclasses.replace(motion, hands=lm.hands.numpy(), params=params)


def test_interpolation_anchors() -> None:
    flagged = np.array([True, False, False, True, True, False, True])
    before, after, weight = interpolation_anchors(flagged)
    np.testing.assert_array_equal(before, [1, 1, 2, 2, 2, 5, 5])
    np.testing.assert_array_equal(after, [1, 1, 2, 5, 5, 5, 5])
    np.testing.assert_allclose(weight, [0, 0, 0, 1 / 3, 2 / 3, 0, 0])


def test_clean_reconstruction_has_no_outliers(clean: HumanMotion) -> None:
    assert not detect(clean).any()


def test_parameter_space_artifacts_are_found_and_undone(clean: HumanMotion) -> None:
    broken = _with_artifacts(clean)
    expected = np.zeros(broken.hand_valid.shape, dtype=bool)
    for t, side in ARTIFACTS:
        expected[t, side] = True
    np.testing.assert_array_equal(detect(broken), expected)
    result = RoundTrip(RigHumanModel()).repair(broken)
    assert result.metrics == {INTERPOLATED: len(ARTIFACTS)}
    assert not detect(result.motion).any()
    repaired = result.motion
    # Parameters: the interpolation of the trusted neighbours, in parameter space.
    t, side = ARTIFACTS[0]
    np.testing.assert_allclose(
        repaired.params["hands"][t, side],
        0.5 * (clean.params["hands"][t - 1, side] + clean.params["hands"][t + 1, side]),
    )
    distal = list(DISTAL_ARM_DOFS)
    np.testing.assert_allclose(
        repaired.params["arms"][t, side, distal],
        0.5
        * (clean.params["arms"][t - 1, side, distal] + clean.params["arms"][t + 1, side, distal]),
    )
    # Landmarks: regenerated through the model, back near the clean hands.
    err = np.linalg.norm(repaired.hands - clean.hands, axis=-1).max()
    assert err < REPAIR_TOL_M
    np.testing.assert_allclose(
        regenerate(RigHumanModel(), repaired.params, repaired.model_state).hands, repaired.hands
    )
    untouched = ~expected
    np.testing.assert_array_equal(repaired.hands[untouched], broken.hands[untouched])


def test_blocked_detection_equals_one_pass(clean: HumanMotion, monkeypatch) -> None:
    import retarget_framework.temporal as temporal
    from retarget_plugins.repair import roundtrip as repair

    rng = np.random.default_rng(7)
    hands = clean.hands.copy()
    for start in rng.choice(np.arange(1, clean.frames - 4), size=15, replace=False):
        R = Rotation.from_rotvec(rng.normal(scale=1.5, size=3)).as_matrix()
        span = slice(start, start + int(rng.integers(1, 4)))
        side = int(rng.integers(0, 2))
        hands[span, side] = (
            hands[span, side, :1] + (hands[span, side] - hands[span, side, :1]) @ R.T
        )
    motion = dataclasses.replace(clean, hands=hands)
    one_pass = temporal.roundtrip_outliers(hands, repair.motion_confidence(motion))
    assert one_pass.sum() > 0
    monkeypatch.setattr(repair, "DETECT_BLOCK_FRAMES", 16)  # many block edges
    np.testing.assert_array_equal(detect(motion), one_pass)


def test_landmark_space_repair_without_parameters() -> None:
    obs = DemoObserver(sequence=SEQUENCE, fps=15.0, perception="exact").observe(SEQUENCE)
    clean = Framewise().reconstruct(obs)
    assert not clean.params
    t, side = 25, 1
    R = Rotation.from_rotvec([0.0, 1.6, 0.0]).as_matrix()
    hands = clean.hands.copy()
    hands[t, side] = hands[t, side, :1] + (hands[t, side] - hands[t, side, :1]) @ R.T
    broken = dataclasses.replace(clean, hands=hands)
    result = RoundTrip(RigHumanModel()).repair(broken)
    assert result.metrics == {INTERPOLATED: 1}
    assert not detect(result.motion).any()
    local = clean.hands - clean.wrists[:, :, None]
    expected = clean.wrists[t, side] + 0.5 * (local[t - 1, side] + local[t + 1, side])
    np.testing.assert_allclose(result.motion.hands[t, side], expected)
    assert "landmark space" in result.motion.notes[-1]


def test_no_repair_keeps_the_motion_and_reports_nothing(clean: HumanMotion) -> None:
    broken = _with_artifacts(clean)
    result = NoRepair().repair(broken)
    assert result.motion is broken
    assert result.metrics == {}  # the roundtrip metric family counts the outliers


def test_bad_detector_options_are_named() -> None:
    with pytest.raises(ConfigError, match="unknown keys"):
        RoundTrip(RigHumanModel(), detector={"threshold": 1.0})
    with pytest.raises(ConfigError, match="max_span"):
        RoundTrip(RigHumanModel(), detector={"max_span": 0})
