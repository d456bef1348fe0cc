"""Palm calibration of eq. (11): a given frame, or frames chosen from evidence."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from retarget_framework.calibration import (
    AUTO,
    FALLBACK_FRAMES,
    MAX_FRAMES,
    NEAR_REFERENCE_DEG,
    ArmDirections,
    calibrate,
    check_calibration_frame,
)
from retarget_framework.errors import ConfigError
from retarget_framework.geometry import rotation_angle_deg, unit

REFERENCE = Rotation.from_rotvec([[0.1, 0.2, 0.3], [-0.1, 0.2, -0.3]]).as_matrix()  # (H, 3, 3)
# The person's palm in the reference posture (constant offset from the robot's).
HUMAN_AT_REST = Rotation.from_rotvec([[0.5, -0.4, 1.0], [0.3, 0.9, -0.2]]).as_matrix()
TRUE_C = REFERENCE @ np.swapaxes(HUMAN_AT_REST, -1, -2)
# The robot's reference arm: hanging, elbow bent 30° forward (robot axes, x forward, z up).
REF_UPPER = np.array([0.0, 0.0, -1.0])
REF_FORE = unit(np.array([np.sin(np.deg2rad(30.0)), 0.0, -np.cos(np.deg2rad(30.0))]))
REF_ARM = ArmDirections(np.stack([REF_UPPER] * 2), np.stack([REF_FORE] * 2))
# The whole arm raised forward by 100° with the wrist as at the reference.
RAISE = Rotation.from_rotvec([0.0, -np.deg2rad(100.0), 0.0]).as_matrix()
WRIST_TURN = Rotation.from_rotvec([np.pi / 2, 0.0, 0.0]).as_matrix()


def _sequence(T: int, far: slice, *, turned_wrist: bool = False, noise_deg: float = 0.0, rng=None):
    """Palms (T, H, 3, 3) and arm directions (T, H, 3): at rest except in ``far``, where the
    arm is raised by RAISE (and the wrist turned 90° with ``turned_wrist``)."""
    palms = np.broadcast_to(HUMAN_AT_REST, (T, 2, 3, 3)).copy()
    upper = np.broadcast_to(REF_UPPER, (T, 2, 3)).copy()
    fore = np.broadcast_to(REF_FORE, (T, 2, 3)).copy()
    palms[far] = RAISE @ (WRIST_TURN if turned_wrist else np.eye(3)) @ palms[far]
    upper[far] = upper[far] @ RAISE.T
    fore[far] = fore[far] @ RAISE.T
    if noise_deg:
        jitter = Rotation.from_rotvec(np.deg2rad(noise_deg) * rng.standard_normal((T * 2, 3)))
        palms = jitter.as_matrix().reshape(T, 2, 3, 3) @ palms
    return palms, ArmDirections(upper, fore), np.ones((T, 2)), np.ones(T, dtype=bool)


def _calibrate(palms, arm, conf, valid, setting=AUTO, **kw):
    return calibrate(
        palms,
        REFERENCE,
        setting,
        arm=arm,
        reference=REF_ARM,
        hand_confidence=conf,
        valid=valid,
        **kw,
    )


def test_a_given_frame_maps_its_palm_to_the_reference() -> None:
    palms, arm, conf, valid = _sequence(10, slice(0, 4), turned_wrist=True)
    cal = _calibrate(palms, arm, conf, valid, 2)
    # Frame 2 is raised with a turned wrist: eq. (11) takes it as the reference posture,
    # and every resting palm is then off by the raise and the turn.
    target = cal.rotation[None] @ palms
    np.testing.assert_allclose(target[2], REFERENCE, atol=1e-12)
    assert rotation_angle_deg(target[6], REFERENCE).min() > 90.0
    assert cal.frames == ((2,), (2,)) and cal.arm_corrected == (False, False)


def test_auto_skips_a_start_far_from_the_reference() -> None:
    palms, arm, conf, valid = _sequence(40, slice(0, 12), turned_wrist=True)
    cal = _calibrate(palms, arm, conf, valid)
    np.testing.assert_allclose(cal.rotation, TRUE_C, atol=1e-9)
    # The frames next to the raise are not steady (their palm is far from its smoothed
    # course) and are left out too.
    for frames in cal.frames:
        assert min(frames) >= 12 and len(frames) >= 24
    assert cal.distance_deg.max() < 1e-6 and cal.arm_corrected == (False, False)
    assert "-39" in cal.describe() and not cal.notes


def test_auto_averages_noise_down(rng: np.random.Generator) -> None:
    palms, arm, conf, valid = _sequence(80, slice(0, 0), noise_deg=4.0, rng=rng)
    single = _calibrate(palms, arm, conf, valid, 0)
    auto = _calibrate(palms, arm, conf, valid)
    assert len(auto.frames[0]) == MAX_FRAMES
    err_single = rotation_angle_deg(single.rotation, TRUE_C).mean()
    err_auto = rotation_angle_deg(auto.rotation, TRUE_C).mean()
    assert err_auto < 0.4 * err_single


def test_auto_ignores_low_confidence_and_jittery_frames() -> None:
    palms, arm, conf, valid = _sequence(40, slice(0, 0))
    conf[:10] = 0.2  # seen, but not trusted
    flipped = Rotation.from_rotvec([0.0, np.pi * 0.6, 0.0]).as_matrix()
    palms[20, 0] = flipped @ palms[20, 0]  # one confident frame whose palm jumps
    cal = _calibrate(palms, arm, conf, valid)
    assert min(cal.frames[0]) >= 10 and 20 not in cal.frames[0]
    np.testing.assert_allclose(cal.rotation, TRUE_C, atol=1e-9)


def test_only_raised_frames_are_corrected_for_the_arm_pose() -> None:
    # The hands are seen only while raised (as in real signing clips). Eq. (11) on such a
    # frame takes the raised palm for the robot's resting palm: its palm target there is
    # the robot's palm at rest, 100° from the robot's palm with its arm raised the same way.
    # With the arm-pose correction the raised palm maps to the raised robot palm.
    palms, arm, conf, valid = _sequence(20, slice(0, 20))
    cal = _calibrate(palms, arm, conf, valid)
    assert cal.arm_corrected == (True, True) and len(cal.frames[0]) == FALLBACK_FRAMES
    raised_robot_palm = RAISE @ REFERENCE
    np.testing.assert_allclose(cal.rotation @ palms[5], raised_robot_palm, atol=1e-9)
    assert any(f"within {NEAR_REFERENCE_DEG:.0f}°" in n for n in cal.notes)
    assert "pose corrected for" in cal.describe()
    plain = _calibrate(palms, arm, conf, valid, 0)
    np.testing.assert_allclose(plain.rotation @ palms[5], REFERENCE, atol=1e-9)
    assert rotation_angle_deg(REFERENCE, raised_robot_palm).min() == pytest.approx(100.0)


def test_a_hand_never_seen_uses_frame_zero_with_a_note() -> None:
    palms, arm, conf, valid = _sequence(10, slice(0, 0))
    conf[:, 1] = 0.0
    cal = _calibrate(palms, arm, conf, valid)
    assert cal.frames[1] == (0,)
    assert any(
        n.startswith("right palm calibration: no frame has the hand seen") for n in cal.notes
    )


def test_settings_are_checked() -> None:
    assert check_calibration_frame("auto") == AUTO
    assert check_calibration_frame(3) == 3
    for bad in (True, -1, "first", 1.5, None):
        with pytest.raises(ConfigError, match="'auto' or a frame index"):
            check_calibration_frame(bad)
    palms, arm, conf, valid = _sequence(3, slice(0, 0))
    with pytest.raises(ConfigError, match=r"calibration_frame=7 is outside sequence 'x'.*0\.\.2"):
        _calibrate(palms, arm, conf, valid, 7, sequence="x")


def test_collapsed_hands_are_not_calibrated_on_and_every_result_is_a_rotation() -> None:
    palms, arm, conf, valid = _sequence(20, slice(0, 0))
    palms[:8] = 0.0  # a hand collapsed onto its wrist has a zero palm frame
    cal = _calibrate(palms, arm, conf, valid)
    assert min(cal.frames[0]) >= 8
    np.testing.assert_allclose(cal.rotation, TRUE_C, atol=1e-9)
    palms[:] = 0.0
    for setting in (AUTO, 3):
        C = _calibrate(palms, arm, conf, valid, setting).rotation
        np.testing.assert_allclose(
            C @ np.swapaxes(C, -1, -2), np.broadcast_to(np.eye(3), C.shape), atol=1e-12
        )
