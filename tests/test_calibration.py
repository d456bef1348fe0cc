"""Palm calibration of eq. (11): a given frame, or frames chosen from evidence."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from retarget_framework.calibration import (
    AUTO,
    MAX_FRAMES,
    NEAR_REFERENCE_DEG,
    calibrate,
    check_calibration_frame,
)
from retarget_framework.errors import ConfigError
from retarget_framework.geometry import rotation_angle_deg

REFERENCE = Rotation.from_rotvec([[0.1, 0.2, 0.3], [-0.1, 0.2, -0.3]]).as_matrix()  # (H, 3, 3)
# The person's palm in the reference posture (constant offset from the robot's).
HUMAN_AT_REST = Rotation.from_rotvec([[0.5, -0.4, 1.0], [0.3, 0.9, -0.2]]).as_matrix()
TRUE_C = REFERENCE @ np.swapaxes(HUMAN_AT_REST, -1, -2)


def _sequence(T: int, far: slice, *, noise_deg: float = 0.0, rng=None):
    """Palms (T, H, 3, 3) resting except in ``far``, where the wrist is turned 90° and the
    arm is 100° from the reference; distances (T, H); confidence (T, H); valid (T,)."""
    palms = np.broadcast_to(HUMAN_AT_REST, (T, 2, 3, 3)).copy()
    distance = np.full((T, 2), 5.0)
    turn = Rotation.from_rotvec([np.pi / 2, 0.0, 0.0]).as_matrix()
    palms[far] = turn @ palms[far]
    distance[far] = 100.0
    if noise_deg:
        jitter = Rotation.from_rotvec(np.deg2rad(noise_deg) * rng.standard_normal((T * 2, 3)))
        palms = jitter.as_matrix().reshape(T, 2, 3, 3) @ palms
    return palms, distance, np.ones((T, 2)), np.ones(T, dtype=bool)


def test_a_given_frame_maps_its_palm_to_the_reference() -> None:
    palms, distance, conf, valid = _sequence(10, slice(0, 4))
    cal = calibrate(palms, REFERENCE, 2, distance_deg=distance, hand_confidence=conf, valid=valid)
    # Frame 2 is in the turned stretch: every resting palm is then off by the 90° turn.
    target = cal.rotation[None] @ palms
    np.testing.assert_allclose(target[2], REFERENCE, atol=1e-12)
    assert rotation_angle_deg(target[6], REFERENCE).max() == pytest.approx(90.0, abs=1e-6)
    assert cal.frames == ((2,), (2,))


def test_auto_skips_a_start_far_from_the_reference() -> None:
    palms, distance, conf, valid = _sequence(40, slice(0, 12))
    cal = calibrate(
        palms, REFERENCE, AUTO, distance_deg=distance, hand_confidence=conf, valid=valid
    )
    np.testing.assert_allclose(cal.rotation, TRUE_C, atol=1e-9)
    # The frames next to the turn are not steady (their palm is far from its smoothed
    # course) and are left out too.
    for frames in cal.frames:
        assert min(frames) >= 12 and len(frames) >= 24
    assert cal.distance_deg.max() == pytest.approx(5.0)
    assert "-39" in cal.describe() and not cal.notes


def test_auto_averages_noise_down(rng: np.random.Generator) -> None:
    palms, distance, conf, valid = _sequence(80, slice(0, 0), noise_deg=4.0, rng=rng)
    single = calibrate(
        palms, REFERENCE, 0, distance_deg=distance, hand_confidence=conf, valid=valid
    )
    auto = calibrate(
        palms, REFERENCE, AUTO, distance_deg=distance, hand_confidence=conf, valid=valid
    )
    assert len(auto.frames[0]) == MAX_FRAMES
    err_single = rotation_angle_deg(single.rotation, TRUE_C).mean()
    err_auto = rotation_angle_deg(auto.rotation, TRUE_C).mean()
    assert err_auto < 0.4 * err_single


def test_auto_ignores_low_confidence_and_jittery_frames(rng: np.random.Generator) -> None:
    palms, distance, conf, valid = _sequence(40, slice(0, 0))
    conf[:10] = 0.2  # seen, but not trusted
    flipped = Rotation.from_rotvec([0.0, np.pi * 0.6, 0.0]).as_matrix()
    palms[20, 0] = flipped @ palms[20, 0]  # one confident frame whose palm jumps
    cal = calibrate(
        palms, REFERENCE, AUTO, distance_deg=distance, hand_confidence=conf, valid=valid
    )
    assert min(cal.frames[0]) >= 10 and 20 not in cal.frames[0]
    np.testing.assert_allclose(cal.rotation, TRUE_C, atol=1e-9)


def test_auto_with_no_frame_near_the_reference_says_so() -> None:
    palms, distance, conf, valid = _sequence(20, slice(0, 20))
    distance[:, :] = np.linspace(60.0, 40.0, 20)[:, None]
    cal = calibrate(
        palms, REFERENCE, AUTO, distance_deg=distance, hand_confidence=conf, valid=valid
    )
    assert cal.frames[0] == (15, 16, 17, 18, 19)  # the nearest five
    assert any(f"within {NEAR_REFERENCE_DEG:.0f}°" in n for n in cal.notes)


def test_a_hand_never_seen_uses_frame_zero_with_a_note() -> None:
    palms, distance, conf, valid = _sequence(10, slice(0, 0))
    conf[:, 1] = 0.0
    cal = calibrate(
        palms, REFERENCE, AUTO, distance_deg=distance, hand_confidence=conf, valid=valid
    )
    assert cal.frames[1] == (0,)
    assert any(n.startswith("right palm calibration: the hand is never seen") for n in cal.notes)


def test_settings_are_checked() -> None:
    assert check_calibration_frame("auto") == AUTO
    assert check_calibration_frame(3) == 3
    for bad in (True, -1, "first", 1.5, None):
        with pytest.raises(ConfigError, match="'auto' or a frame index"):
            check_calibration_frame(bad)
    palms, distance, conf, valid = _sequence(3, slice(0, 0))
    with pytest.raises(ConfigError, match=r"calibration_frame=7 is outside sequence 'x'.*0\.\.2"):
        calibrate(
            palms,
            REFERENCE,
            7,
            distance_deg=distance,
            hand_confidence=conf,
            valid=valid,
            sequence="x",
        )
