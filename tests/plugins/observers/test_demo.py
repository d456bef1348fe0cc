"""The demo observer: synthetic sequences with ground truth."""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np
import pluggy
import pytest

from retarget_framework.errors import ConfigError
from retarget_framework.geometry import arm_geometry, camera_to_robot, palm_frames
from retarget_framework.plugins import hookspecs
from retarget_framework.types import (
    BODY_KEYPOINTS,
    HAND_INDEX,
    HAND_LITTLE,
    HAND_MIDDLE,
    HAND_RING,
    HAND_THUMB,
    LEFT,
    OBSERVATION_FRAME_FIELDS,
    R_CAMERA_TO_ROBOT,
    RIGHT,
    GroundTruth,
    HumanMotion,
    Observations,
)
from retarget_plugins.observers.demo import (
    HAND_STATES,
    HARD_SEQUENCES,
    LIBRARY,
    SELECTIONS,
    SEQUENCES,
    DemoObserver,
    DemoObserverConfig,
    body_to_camera,
    in_image,
)
from retarget_plugins.observers.demo.sequences import (
    HANDSHAPES,
    REST,
    REST_HOLD_S,
    UPRIGHT,
    ArmPose,
    TorsoPose,
    sample,
)
from retarget_plugins.observers.demo.skeleton import (
    ARM_ANGLES,
    ARM_RANGES_DEG,
    TORSO_ANGLES,
    TORSO_RANGES_DEG,
    BodyDimensions,
    forward_kinematics,
    hand_landmarks_local,
    rot_z,
    torso_rotation,
    turn_torso,
)

CONF_DIR = Path(__file__).resolve().parents[3] / "conf"
EXACT = 1e-12  # [m] same arithmetic, rounding only
LENGTH_TOL = 1e-9  # [m] segment length drift allowed by forward kinematics
DIMS = BodyDimensions()
SIGNS = [n for n, s in SEQUENCES.items() if s.kind == "sign"]
GRASPS = [n for n, s in SEQUENCES.items() if s.kind == "grasp"]
BILATERAL = [n for n in SIGNS if SEQUENCES[n].bilateral]


@pytest.fixture(scope="module")
def observed() -> dict[str, Observations]:
    return {obs.sequence: obs for obs in DemoObserver()}


def _truth(obs: Observations) -> GroundTruth:
    assert obs.truth is not None
    return obs.truth


def _motion(obs: Observations) -> HumanMotion:
    return _truth(obs).motion


def _states(obs: Observations) -> tuple[tuple[str, ...], tuple[str, ...]]:
    states = _truth(obs).hand_states
    assert states is not None
    return states


def _a(value: np.ndarray | None) -> np.ndarray:
    """An optional array that the demo always provides."""
    assert value is not None
    return value


def _robot(obs: Observations, points_camera: np.ndarray) -> np.ndarray:
    """Camera points -> robot axes, relative to the shoulder midpoint [m]."""
    mid = _motion(obs).shoulders.mean(axis=1)
    return camera_to_robot(points_camera - mid.reshape(-1, *([1] * (points_camera.ndim - 2)), 3))


def test_library_holds_the_papers_sixteen_sequences() -> None:
    assert {"grasp_right_mid", "thank_you", "person"} <= set(SEQUENCES)
    assert len(SIGNS) == 10 and len(GRASPS) == 6
    assert len(BILATERAL) >= 5
    assert "person" in BILATERAL and "thank_you" not in BILATERAL


def test_registration_hook_lives_on_the_entry_point_module() -> None:
    import retarget_plugins.observers as entry_module

    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    pm.register(entry_module)
    entries = [e for result in pm.hook.retarget_framework_register() for e in result]
    demo = [e for e in entries if (e.group, e.name) == ("observer", "demo")]
    assert len(demo) == 1 and demo[0].node is DemoObserverConfig


def test_yaml_preset_composes_and_instantiates() -> None:
    from hydra import compose, initialize_config_dir
    from hydra.core.config_store import ConfigStore
    from hydra.utils import instantiate

    ConfigStore.instance().store(group="observer", name="base_demo", node=DemoObserverConfig)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose(overrides=["+observer=demo", "observer.sequence=person"])
    observer = instantiate(cfg.observer)
    assert isinstance(observer, DemoObserver)
    assert observer.sequences() == ["person"]


def test_unknown_sequence_lists_valid_names() -> None:
    with pytest.raises(ConfigError) as err:
        DemoObserver(sequence="wave")
    message = str(err.value)
    assert "'wave'" in message
    for name in ("all", "hard", "everything", "person", "thank_you", "fists_at_face"):
        assert repr(name) in message


@pytest.mark.parametrize(
    "option", [{"fps": 0.0}, {"frames_scale": -1.0}, {"noise_m": -0.1}, {"noise_px": np.nan}]
)
def test_bad_numbers_are_config_errors(option: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        DemoObserver(**option)


def test_sequences_selection() -> None:
    assert DemoObserver().sequences() == list(SEQUENCES)
    assert DemoObserver(sequence="thank_you").sequences() == ["thank_you"]
    with pytest.raises(ConfigError):
        DemoObserver(sequence="thank_you").observe("person")


def test_deterministic_for_a_seed() -> None:
    a = DemoObserver(sequence="person", seed=3, noise_m=0.01, noise_px=1.0).observe("person")
    b = DemoObserver(sequence="person", seed=3, noise_m=0.01, noise_px=1.0).observe("person")
    c = DemoObserver(sequence="person", seed=4, noise_m=0.01, noise_px=1.0).observe("person")
    for name in ("init_body_3d", "init_hand_3d", "body_2d", "hand_2d", "hand_local_3d"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.init_body_3d, c.init_body_3d)
    # A sequence's noise does not depend on which other sequences are generated.
    d = DemoObserver(seed=3, noise_m=0.01, noise_px=1.0).observe("person")
    np.testing.assert_array_equal(a.init_hand_3d, d.init_hand_3d)


def test_shapes_and_contents(observed: dict[str, Observations]) -> None:
    for name, obs in observed.items():
        T = obs.frames
        assert 60 <= T <= 150, name
        assert obs.fps == 30.0 and obs.sources == ("demo",) and obs.image_size == (640, 480)
        assert obs.valid.all()
        assert obs.init_body_3d is not None and obs.init_hand_3d is not None
        assert obs.hand_local_3d is not None and obs.hand_local_conf is not None
        assert obs.body_2d_conf is not None and obs.hand_2d_conf is not None
        assert obs.init_body_3d.shape == (T, 10, 3)
        assert obs.init_hand_3d.shape == (T, 2, 21, 3)
        assert (obs.body_2d_conf == 1).all() and (obs.hand_2d_conf == 1).all()
        truth = obs.truth
        assert truth is not None and truth.hand_states is not None
        assert truth.motion.frames == T
        for states in truth.hand_states:
            assert len(states) == T and set(states) <= set(HAND_STATES)


def test_noise_free_init_equals_truth(observed: dict[str, Observations]) -> None:
    for obs in observed.values():
        motion = _motion(obs)
        body = obs.init_body_3d
        assert body is not None
        np.testing.assert_array_equal(obs.init_hand_3d, motion.hands)
        np.testing.assert_array_equal(body[:, 2:4], motion.shoulders)
        np.testing.assert_array_equal(body[:, 4:6], motion.elbows)
        np.testing.assert_array_equal(body[:, 6:8], motion.wrists)
        np.testing.assert_array_equal(body[:, 1], motion.neck)
        np.testing.assert_allclose(
            _a(obs.hand_local_3d), motion.hands - motion.wrists[:, :, None], atol=EXACT
        )


def test_noise_perturbs_the_initialisation_only() -> None:
    clean = DemoObserver(sequence="can").observe("can")
    noisy = DemoObserver(sequence="can", noise_m=0.02).observe("can")
    np.testing.assert_array_equal(_motion(noisy).hands, _motion(clean).hands)
    np.testing.assert_array_equal(noisy.hand_2d, clean.hand_2d)
    error = _a(noisy.init_hand_3d) - _a(clean.init_hand_3d)
    assert 0.018 < error.std() < 0.022
    np.testing.assert_array_equal(_a(noisy.hand_local_3d)[:, :, 0], 0.0)


def test_projection_inside_image_and_consistent(observed: dict[str, Observations]) -> None:
    for name, obs in observed.items():
        w, h = obs.image_size
        for pts2d in (obs.body_2d, obs.hand_2d):
            assert pts2d is not None
            assert (pts2d[..., 0] > 0).all() and (pts2d[..., 0] < w).all(), name
            assert (pts2d[..., 1] > 0).all() and (pts2d[..., 1] < h).all(), name
        uvw = _a(obs.init_hand_3d) @ obs.intrinsics.T
        np.testing.assert_allclose(_a(obs.hand_2d), uvw[..., :2] / uvw[..., 2:], atol=1e-9)


def test_person_faces_the_camera_at_a_distance(observed: dict[str, Observations]) -> None:
    motion = _motion(observed["person"])
    assert np.all((motion.shoulders[..., 2] > 2.3) & (motion.shoulders[..., 2] < 2.7))
    # The person's left shoulder is on the image right (camera +x).
    assert np.all(motion.shoulders[:, LEFT, 0] > motion.shoulders[:, RIGHT, 0])
    width = np.linalg.norm(motion.shoulders[:, LEFT] - motion.shoulders[:, RIGHT], axis=-1)
    np.testing.assert_allclose(width, DIMS.shoulder_width, atol=LENGTH_TOL)
    assert 0.36 <= DIMS.shoulder_width <= 0.40


def test_segment_lengths_constant(observed: dict[str, Observations]) -> None:
    fingers = (HAND_THUMB, HAND_INDEX, HAND_MIDDLE, HAND_RING, HAND_LITTLE)
    for obs in observed.values():
        m = _motion(obs)
        upper = np.linalg.norm(m.elbows - m.shoulders, axis=-1)
        fore = np.linalg.norm(m.wrists - m.elbows, axis=-1)
        np.testing.assert_allclose(upper, DIMS.upper_arm, atol=LENGTH_TOL)
        np.testing.assert_allclose(fore, DIMS.forearm, atol=LENGTH_TOL)
        for ids in fingers:
            chain = m.hands[:, :, [0, *ids]]
            bones = np.linalg.norm(np.diff(chain, axis=2), axis=-1)  # (T, H, 4)
            np.testing.assert_allclose(
                bones, np.broadcast_to(bones[:1], bones.shape), atol=LENGTH_TOL
            )
        span = np.linalg.norm(m.hands[:, :, HAND_MIDDLE[0]] - m.hands[:, :, 0], axis=-1)
        assert np.all(span > 0.08)
    assert 0.17 <= DIMS.hand.length <= 0.20


def test_hand_landmark_zero_is_the_wrist(observed: dict[str, Observations]) -> None:
    for obs in observed.values():
        m = _motion(obs)
        np.testing.assert_allclose(m.hands[:, :, 0], m.wrists, atol=EXACT)


def test_palm_frames_orthonormal_right_handed(observed: dict[str, Observations]) -> None:
    for obs in observed.values():
        R = palm_frames(_motion(obs).hands)
        eye = np.broadcast_to(np.eye(3), R.shape)
        np.testing.assert_allclose(np.swapaxes(R, -1, -2) @ R, eye, atol=1e-9)
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)


def test_hands_mirror_each_other_in_the_rest_posture(observed: dict[str, Observations]) -> None:
    hands = _motion(observed["person"]).hands[0]
    mirrored_left = hands[LEFT] * np.array([-1.0, 1.0, 1.0])  # the body midline is camera x = 0
    np.testing.assert_allclose(mirrored_left, hands[RIGHT], atol=EXACT)
    # Rest posture: the right palm faces the thigh (medial, robot +y), thumb forward.
    R = camera_to_robot(palm_frames(hands[RIGHT]).T).T  # columns in robot axes
    assert R[1, 2] > 0.9  # palm normal toward the body's left = medial for the right hand
    assert R[2, 0] < -0.9  # fingers down
    assert R[0, 1] < -0.9  # index -> little points backward: the thumb side is in front


def test_every_sequence_starts_relaxed(observed: dict[str, Observations]) -> None:
    hold = int(REST_HOLD_S * 30)
    reference = _motion(observed["person"])
    for name, obs in observed.items():
        m = _motion(obs)
        for part in ("elbows", "wrists", "hands"):
            arr = getattr(m, part)
            np.testing.assert_allclose(arr[:hold], arr[:1].repeat(hold, 0), atol=EXACT)
            np.testing.assert_allclose(arr[0], getattr(reference, part)[0], atol=EXACT)
        geo = arm_geometry(
            camera_to_robot(m.shoulders[0]),
            camera_to_robot(m.elbows[0]),
            camera_to_robot(m.wrists[0]),
        )
        assert np.all(geo.forearm[:, 2] < -0.9), name
        assert np.all(geo.upper_arm[:, 2] < -0.95), name
        np.testing.assert_allclose(np.rad2deg(geo.flexion_rad), 10.0, atol=0.5)
        assert _states(obs)[0][0] == _states(obs)[1][0] == "open"


def test_bilateral_signs_move_both_hands_with_height_differences(
    observed: dict[str, Observations],
) -> None:
    for name in BILATERAL:
        m = _motion(observed[name])
        wrists = camera_to_robot(m.wrists)
        travel = np.linalg.norm(wrists - wrists[:1], axis=-1).max(axis=0)
        assert np.all(travel > 0.15), name
        width = np.linalg.norm(m.shoulders[:, LEFT] - m.shoulders[:, RIGHT], axis=-1)
        dh = wrists[:, RIGHT, 2] - wrists[:, LEFT, 2]
        assert np.mean(np.abs(dh) > 0.05 * width) > 0.1, name


def test_unilateral_sequences_keep_the_other_arm_relaxed(
    observed: dict[str, Observations],
) -> None:
    for name, spec in SEQUENCES.items():
        if spec.bilateral:
            continue
        passive = LEFT if name != "grasp_left_mid" and name != "grasp_left_high" else RIGHT
        m = _motion(observed[name])
        np.testing.assert_allclose(m.hands[:, passive], m.hands[:1, passive].repeat(m.frames, 0))
        assert set(_states(observed[name])[passive]) == {"open"}


def test_signs_use_realistic_elbow_flexion_and_palm_rotation(
    observed: dict[str, Observations],
) -> None:
    for name in SIGNS:
        m = _motion(observed[name])
        geo = arm_geometry(
            camera_to_robot(m.shoulders), camera_to_robot(m.elbows), camera_to_robot(m.wrists)
        )
        active = RIGHT  # every sign is right-dominant
        peak = np.rad2deg(geo.flexion_rad[:, active]).max()
        assert 60.0 <= peak <= 140.0, name
        palms = palm_frames(m.hands[:, active])
        rel = np.swapaxes(palms[:1], -1, -2) @ palms
        angle = np.rad2deg(np.arccos(np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))
        assert angle.max() > 30.0, name


def test_hands_stay_out_of_the_torso_and_apart(observed: dict[str, Observations]) -> None:
    for name, obs in observed.items():
        m = _motion(obs)
        hands = _robot(obs, m.hands)  # (T, H, 21, 3) from the shoulder midpoint
        x, y, z = hands[..., 0], hands[..., 1], hands[..., 2]
        inside = (x < DIMS.chest_front) & (np.abs(y) < 0.15) & (z < -0.02) & (z > -DIMS.hip_drop)
        assert not inside.any(), name
        gap = np.linalg.norm(m.hands[:, LEFT, :, None] - m.hands[:, RIGHT, None], axis=-1)
        assert gap.min() > 0.03, name


def test_grasp_sequences(observed: dict[str, Observations]) -> None:
    for name in GRASPS:
        obs = observed[name]
        truth = obs.truth
        assert truth is not None and truth.kind == "grasp"
        side = SEQUENCES[name].grasp_side
        assert side is not None
        states = _states(obs)[side]
        onset = truth.grasp_onset_frame
        assert onset is not None and 20 < onset < obs.frames - 10
        assert set(states[:onset]) == {"open"} and set(states[onset:]) == {"grasp"}
        obj = truth.object_position_camera
        assert obj is not None and obj.shape == (3,)
        # The object sits in the closed hand: near the palm, in front of the body.
        palm = truth.motion.hands[-1, side, [0, 5, 9, 13, 17]].mean(axis=0)
        assert 0.02 < np.linalg.norm(obj - palm) < 0.08, name
        assert obj[2] < truth.motion.shoulders[0, side, 2] - 0.2
    right_mid = observed["grasp_right_mid"].truth
    assert right_mid is not None and right_mid.object_position_camera is not None
    assert right_mid.object_position_camera[0] < 0.0  # the person's right is the image left
    for name in SIGNS:
        sign = observed[name].truth
        assert sign is not None and sign.kind == "sign" and sign.grasp_onset_frame is None
        assert sign.object_position_camera is None


def test_required_handshapes(observed: dict[str, Observations]) -> None:
    assert set(_states(observed["thank_you"])[RIGHT]) == {"open"}
    assert set(_states(observed["person"])[LEFT]) == {"open"}
    used = {s for obs in observed.values() for hs in _states(obs) for s in hs}
    assert used >= set(HAND_STATES) - {"three"}


def test_handshape_presets_bend_the_right_fingers() -> None:
    def extension(shape: str) -> np.ndarray:
        pts = hand_landmarks_local(HANDSHAPES[shape], DIMS.hand)
        tips = np.array([pts[ids[-1]] for ids in (HAND_INDEX, HAND_MIDDLE, HAND_RING, HAND_LITTLE)])
        return np.linalg.norm(tips, axis=-1)  # wrist -> fingertip [m]

    straight, curled = extension("open"), extension("fist")
    assert np.all(straight > 0.14) and np.all(curled < 0.10)
    expected = {"one": 1, "two": 2, "three": 3, "four": 4, "thumb": 0, "grasp": 0}
    for shape, n_up in expected.items():
        up = extension(shape) > 0.13
        assert up.tolist() == [True] * n_up + [False] * (4 - n_up), shape


def test_fps_and_frames_scale_keep_the_motion() -> None:
    base = DemoObserver(sequence="person").observe("person")
    fast = DemoObserver(sequence="person", fps=60.0).observe("person")
    slow = DemoObserver(sequence="person", frames_scale=2.0).observe("person")
    assert fast.frames == slow.frames == 2 * (base.frames - 1) + 1
    assert fast.fps == 60.0 and slow.fps == 30.0
    np.testing.assert_allclose(_a(fast.init_hand_3d)[::2], _a(base.init_hand_3d), atol=EXACT)


# --- The paper's sixteen are unchanged -----------------------------------------------------

# Fingerprints of every observation and truth array of each original sequence, for
# `perception=exact` and for `realistic` with noise on top: FINGERPRINT_PROJECTIONS fixed
# random projections of all their values (NaN replaced by a sentinel), the count of NaNs and
# a SHA-256 of the non-numeric parts. They were bit-level SHA-256 digests, computed before
# the hard sequences, torso and camera poses and out-of-image masking were added (commit
# 7c94af4; `realistic` re-pinned when the simulated depth drift was scaled to its RMS); a
# fresh install on 2026-12-22 (numpy 2.3.5, scipy 1.17.1) changed the last bits of the same
# data (the pinned values below still agree to 1e-12), so the comparison is now to 1e-9
# relative: any real change of the data moves a projection by far more, rounding in a
# library does not. Re-pinned then with the same data (the pinned values below unchanged)
# and the new `init_body_3d_conf`.
_REALISTIC_NOISY = {"perception": "realistic", "seed": 7, "noise_m": 0.01, "noise_px": 1.0}
FINGERPRINT_PROJECTIONS = 3
FINGERPRINT_RTOL = 1e-9
_NAN_SENTINEL = 1234.5
_ORIGINAL_FINGERPRINTS: dict[str, dict[str, tuple[tuple[float, ...], int, str]]] = {
    "exact": {
        "person": (
            (-44670.53698897508, 12810.028944173484, 6816.047194175274),
            0,
            "d228f9d160c4c8e5",
        ),
        "you": ((-23197.12463784721, 9614.81138429294, 9834.077936651025), 0, "4cf64346bd884110"),
        "can": ((-45515.93025377748, 4973.49393272416, 22571.071241107027), 0, "45fb89c95118ca44"),
        "name": (
            (-44723.251725971706, 17091.265018301678, 28103.894303195055),
            0,
            "9b70b4c05eb9a3a3",
        ),
        "good": (
            (-40751.042566495664, 20872.686226214468, 19275.36025232731),
            0,
            "ee2e9669173a943f",
        ),
        "work": ((-40997.3426610467, 6880.986562253961, 36845.68538354292), 0, "d8f653103a643f97"),
        "meeting": (
            (-45983.10182851865, 25249.42833557682, 22246.15665765421),
            0,
            "6041ae150f8f7622",
        ),
        "i": ((-42220.05192898027, 8252.875206337154, 38901.48176717128), 0, "bfafc697433729fb"),
        "love": (
            (-44859.1166277872, 15062.837896784531, 30911.153351899116),
            0,
            "6e8b5f57e34287be",
        ),
        "thank_you": (
            (-25492.530291786195, 6780.429075975838, 10549.950961199851),
            0,
            "b420d99f3e02cdbe",
        ),
        "grasp_right_mid": (
            (-39259.69784309945, 8780.499638444053, 37592.25643956739),
            0,
            "977a719e877b1d3d",
        ),
        "grasp_right_high": (
            (-32831.54126747105, 3783.9894910938633, 38011.96226666884),
            0,
            "b3142ad1d098a0a6",
        ),
        "grasp_right_low": (
            (-43315.69593446788, 11606.162449959571, 37254.56610556105),
            0,
            "4d88b1fbaa42d8da",
        ),
        "grasp_right_center": (
            (-41448.7730020392, 7984.986682625076, 39316.25524465229),
            0,
            "a3871e0ed99af9ae",
        ),
        "grasp_left_mid": (
            (-50030.62516823991, 18512.835490704307, 35936.96059207262),
            0,
            "b71c7c889b1e8894",
        ),
        "grasp_left_high": (
            (-52581.23975768428, 21395.04172800733, 34592.901523341614),
            0,
            "8e93937c64aec39d",
        ),
    },
    "realistic": {
        "person": (
            (-24190.246665822433, 15936.634148389845, 7758.139363327031),
            105,
            "91f11dac311569da",
        ),
        "you": (
            (-17282.401784063637, -12715.102295741517, -1722.4522217897816),
            630,
            "ddfc3296765dda3b",
        ),
        "can": (
            (-53613.35964554263, 12520.157638750921, -7978.2718021879),
            630,
            "d52fa3cfda8b921b",
        ),
        "name": (
            (-72745.56565474434, 41704.93232728348, 43154.599142879655),
            210,
            "d7155e14cf9d47da",
        ),
        "good": (
            (-28038.01548417675, 14788.778719391568, -14867.612953993133),
            630,
            "64fe659e2f79db88",
        ),
        "work": (
            (-58277.587325583845, 32070.723033869064, 45982.62403266617),
            315,
            "5a2fc73c4ff30375",
        ),
        "meeting": (
            (-86623.63169438916, 12983.562809803389, -6917.7836657393755),
            945,
            "06a421f516fcea0a",
        ),
        "i": (
            (-55599.33903786842, 10988.539479963423, -5536.9598737077995),
            735,
            "7e5ff76f9dd4db3b",
        ),
        "love": (
            (-59982.58005836052, -5325.44064368915, 49065.119065384366),
            420,
            "da3598e2da8ce4f0",
        ),
        "thank_you": (
            (-35350.95869148744, 8838.645656264851, 7880.087426062289),
            105,
            "38f7c97113f66f8d",
        ),
        "grasp_right_mid": (
            (-38899.7578115739, 8504.596843195932, 38136.55242310073),
            0,
            "06bef9e0d74b001b",
        ),
        "grasp_right_high": (
            (-45012.73492982253, -8312.86523656332, 24080.076063321092),
            525,
            "de9db737e1d46728",
        ),
        "grasp_right_low": (
            (-54094.3270276437, 62419.70214507738, 30067.29939931772),
            525,
            "e8af71bdf1c2caa7",
        ),
        "grasp_right_center": (
            (-26231.50425279197, 75445.37001145282, 7424.366498670591),
            630,
            "9fa3ba425e1d39d3",
        ),
        "grasp_left_mid": (
            (-75878.79079170273, 10682.984547586108, 35709.018388127966),
            735,
            "fecf77245da3b95d",
        ),
        "grasp_left_high": (
            (-76206.20337615076, -36643.25288282777, 47605.87787809516),
            1050,
            "eb3e68b5d4dedfc6",
        ),
    },
}


def _fingerprint(obs: Observations) -> tuple[tuple[float, ...], int, str]:
    truth = _truth(obs)
    arrays = [(name, getattr(obs, name)) for name in ("intrinsics", *OBSERVATION_FRAME_FIELDS)] + [
        (f"truth.{name}", getattr(truth.motion, name))
        for name in (
            "shoulders",
            "elbows",
            "wrists",
            "hands",
            "neck",
            "hips",
            "valid",
            "hand_valid",
        )
    ]
    if truth.object_position_camera is not None:
        arrays.append(("object", truth.object_position_camera))
    projections = np.zeros(FINGERPRINT_PROJECTIONS)
    nans = 0
    h = hashlib.sha256()
    for name, value in arrays:
        a = np.asarray(value, dtype=np.float64).ravel()
        nans += int(np.isnan(a).sum())
        a = np.where(np.isnan(a), _NAN_SENTINEL, a)
        rng = np.random.default_rng(list(name.encode()))
        projections += rng.standard_normal((FINGERPRINT_PROJECTIONS, a.size)) @ a
        h.update(f"{name}{np.asarray(value).dtype}{np.shape(value)}".encode())
    extras = (truth.hand_states, truth.grasp_onset_frame, truth.kind, obs.notes, obs.fps)
    h.update(repr((*extras, obs.image_size)).encode())
    return tuple(float(x) for x in projections), nans, h.hexdigest()[:16]


@pytest.mark.parametrize("mode", ["exact", "realistic"])
def test_original_sequences_are_unchanged(mode: str) -> None:
    observer = DemoObserver(**({} if mode == "exact" else _REALISTIC_NOISY))
    for name in SEQUENCES:
        projections, nans, digest = _fingerprint(observer.observe(name))
        want_projections, want_nans, want_digest = _ORIGINAL_FINGERPRINTS[mode][name]
        assert (nans, digest) == (want_nans, want_digest), name
        np.testing.assert_allclose(
            projections, want_projections, rtol=FINGERPRINT_RTOL, err_msg=name
        )


def test_original_sequences_pinned_values() -> None:
    exact = DemoObserver().observe("thank_you")
    assert exact.frames == 109
    np.testing.assert_allclose(
        _a(exact.hand_2d)[50, 1, 8], [316.37067574075934, 155.6807028714765], rtol=1e-12
    )
    np.testing.assert_allclose(
        _motion(exact).wrists[60, 1],
        [-0.16585816785908647, -0.055007620131439505, 2.1102449426960868],
        rtol=1e-12,
    )
    real = DemoObserver(**_REALISTIC_NOISY).observe("grasp_left_high")
    assert real.frames == 91
    np.testing.assert_allclose(
        _a(real.init_hand_3d)[40, 0, 12],
        [0.2604707856605923, -0.0961106708156749, 2.0994703131415093],
        rtol=1e-12,
    )
    np.testing.assert_allclose(
        _a(real.body_2d)[33, 6], [407.2829809222123, 224.4442441848459], rtol=1e-12
    )
    assert float(_a(real.hand_2d_conf).sum()) == 3612.0
    assert int(np.isnan(_a(real.hand_2d)).sum()) == 420


# --- The hard sequences ---------------------------------------------------------------------

HARD = list(HARD_SEQUENCES)
OUT_OF_IMAGE = ["hands_above_frame", "sweep_out_side"]
NOSE = BODY_KEYPOINTS.index("nose")
CORE_BODY = [BODY_KEYPOINTS.index(k) for k in ("nose", "neck")] + [
    BODY_KEYPOINTS.index(f"{side}_{joint}")
    for side in ("left", "right")
    for joint in ("shoulder", "hip")
]


@pytest.fixture(scope="module")
def hard() -> dict[str, Observations]:
    return {obs.sequence: obs for obs in DemoObserver(sequence="hard")}


def _torso_from_truth(motion: HumanMotion) -> np.ndarray:
    """(T, 3, 3) columns forward, left, up in camera coordinates, built as the product
    does from the true shoulders and hips: up = hip midpoint -> shoulder midpoint, left =
    the shoulder line (right -> left) made orthogonal to it, forward = left x up."""
    hips = _a(motion.hips)
    up = motion.shoulders.mean(axis=1) - hips.mean(axis=1)
    up /= np.linalg.norm(up, axis=-1, keepdims=True)
    lateral = motion.shoulders[:, LEFT] - motion.shoulders[:, RIGHT]
    left = lateral - np.sum(lateral * up, axis=-1, keepdims=True) * up
    left /= np.linalg.norm(left, axis=-1, keepdims=True)
    return np.stack([np.cross(left, up), left, up], axis=-1)


def _in_torso(motion: HumanMotion, points_camera: np.ndarray) -> np.ndarray:
    """(T, ..., 3) camera points -> the true torso frame, from the shoulder midpoint [m]."""
    R = _torso_from_truth(motion)
    extra = points_camera.ndim - 2
    d = points_camera - motion.shoulders.mean(axis=1).reshape(-1, *([1] * extra), 3)
    Rt = np.swapaxes(R, -1, -2).reshape(R.shape[0], *([1] * extra), 3, 3)
    return (Rt @ d[..., None])[..., 0]


def _frame(time_s: float) -> int:
    """The frame at a time [s] of a sequence at the default 30 frames/s."""
    return round(time_s * 30)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.sum(a * b, axis=-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.rad2deg(np.arccos(np.clip(cos, -1.0, 1.0)))


def test_hard_library_covers_what_real_people_do() -> None:
    assert 10 <= len(HARD) <= 12
    assert not set(HARD) & set(SEQUENCES)
    assert list(LIBRARY) == [*SEQUENCES, *HARD]
    specs = list(HARD_SEQUENCES.values())
    assert sum(s.moves_torso for s in specs) >= 8
    assert [s.name for s in specs if s.start_arms != (REST, REST)] == ["fists_at_face"]
    assert all(2.5 <= s.duration_s <= 4.0 for s in specs)
    turned = [s for s in specs if any(abs(p.yaw) >= 30 for _, p in (*s.torso, (0, s.start_torso)))]
    leaning = [s for s in specs if any(p.pitch >= 15 for _, p in (*s.torso, (0, s.start_torso)))]
    rolled = [s for s in specs if any(abs(p.roll) >= 10 for _, p in (*s.torso, (0, s.start_torso)))]
    assert len(turned) >= 4 and len(leaning) >= 3 and len(rolled) >= 3
    assert {p.yaw > 0 for s in turned for _, p in (*s.torso, (0, s.start_torso)) if p.yaw}
    assert any(s.start_torso != UPRIGHT for s in specs)  # held from frame 0
    oblique = [s for s in specs if abs(s.camera.azimuth_deg) >= 30 or s.camera.elevation_deg >= 20]
    assert len(oblique) >= 2
    grasps = [s for s in specs if s.kind == "grasp"]
    assert any(any(p.yaw <= -30 for _, p in s.torso) for s in grasps)
    assert any(any(p.pitch >= 20 for _, p in s.torso) for s in grasps)
    # Every sequence of either set reaches every arm and torso key inside its range.
    for spec in LIBRARY.values():
        arms = [*spec.start_arms, *(p for track in spec.arms for _, p in track)]
        for pose in arms:
            for name, value in zip(ARM_ANGLES, pose, strict=True):
                lo, hi = ARM_RANGES_DEG[name]
                assert lo <= value <= hi, (spec.name, name, value)
        for torso in (spec.start_torso, *(p for _, p in spec.torso)):
            for name, value in zip(TORSO_ANGLES, torso, strict=True):
                lo, hi = TORSO_RANGES_DEG[name]
                assert lo <= value <= hi, (spec.name, name, value)


def test_a_key_outside_its_anatomical_range_is_refused() -> None:
    spec = HARD_SEQUENCES["turn_point_you"]
    too_bent = ArmPose(40, 5, 10, 160, 0, 0, 0)  # elbow flexion beyond 150 deg
    with pytest.raises(ValueError, match="elbow_flex=160"):
        dataclasses.replace(spec, arms=(((1.0, too_bent),), spec.arms[1]))
    with pytest.raises(ValueError, match="pitch=75"):
        dataclasses.replace(spec, torso=((1.0, TorsoPose(0, 75, 0)),))
    with pytest.raises(ValueError, match="unknown handshapes"):
        dataclasses.replace(spec, start_hands=("wave", "relaxed"))


def test_set_selection() -> None:
    assert not set(SELECTIONS) & set(LIBRARY)  # a set name never shadows a sequence
    assert DemoObserver(sequence="all").sequences() == list(SEQUENCES)
    assert DemoObserver(sequence="hard").sequences() == HARD
    assert DemoObserver(sequence="everything").sequences() == [*SEQUENCES, *HARD]
    assert DemoObserver(sequence="box_turn").sequences() == ["box_turn"]
    with pytest.raises(ConfigError, match="'box_turn'"):
        DemoObserver().observe("box_turn")  # `all` holds the paper's sixteen only
    assert DemoObserver(sequence="everything").observe("box_turn").sequence == "box_turn"


def test_yaml_preset_selects_the_hard_set() -> None:
    from hydra import compose, initialize_config_dir
    from hydra.core.config_store import ConfigStore
    from hydra.utils import instantiate

    ConfigStore.instance().store(group="observer", name="base_demo", node=DemoObserverConfig)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose(overrides=["+observer=demo", "observer.sequence=hard"])
    assert instantiate(cfg.observer).sequences() == HARD


@pytest.mark.parametrize("name", HARD)
def test_hard_sequence_has_finite_rigid_truth(hard: dict[str, Observations], name: str) -> None:
    obs = hard[name]
    m = _motion(obs)
    assert 75 <= obs.frames <= 121 and obs.valid.all()
    for part in ("shoulders", "elbows", "wrists", "hands", "neck", "hips"):
        assert np.isfinite(getattr(m, part)).all(), (name, part)
    assert m.hand_valid.all()
    np.testing.assert_allclose(np.linalg.norm(m.elbows - m.shoulders, axis=-1), DIMS.upper_arm)
    np.testing.assert_allclose(np.linalg.norm(m.wrists - m.elbows, axis=-1), DIMS.forearm)
    width = np.linalg.norm(m.shoulders[:, LEFT] - m.shoulders[:, RIGHT], axis=-1)
    np.testing.assert_allclose(width, DIMS.shoulder_width, atol=LENGTH_TOL)
    hips = _a(m.hips)
    np.testing.assert_allclose(
        np.linalg.norm(hips[:, LEFT] - hips[:, RIGHT], axis=-1), DIMS.hip_width, atol=LENGTH_TOL
    )
    spine = np.linalg.norm(m.shoulders.mean(axis=1) - hips.mean(axis=1), axis=-1)
    np.testing.assert_allclose(spine, DIMS.hip_drop, atol=LENGTH_TOL)
    for ids in (HAND_THUMB, HAND_INDEX, HAND_MIDDLE, HAND_RING, HAND_LITTLE):
        bones = np.linalg.norm(np.diff(m.hands[:, :, [0, *ids]], axis=2), axis=-1)
        np.testing.assert_allclose(bones, np.broadcast_to(bones[:1], bones.shape), atol=LENGTH_TOL)
    np.testing.assert_allclose(m.hands[:, :, 0], m.wrists, atol=EXACT)
    states = _states(obs)
    assert all(len(side) == obs.frames and set(side) <= set(HAND_STATES) for side in states)


@pytest.mark.parametrize("name", HARD)
def test_torso_frame_from_true_shoulders_and_hips_is_the_authored_one(
    hard: dict[str, Observations], name: str
) -> None:
    observer = DemoObserver(sequence="hard")
    built = _torso_from_truth(_motion(hard[name]))
    authored = observer.torso_frames_camera(name)
    np.testing.assert_allclose(built, authored, atol=1e-12)
    # ...and the authored frame is the spec's camera and torso angles, composed here
    # from first principles: the camera turned by (azimuth, elevation) about the body
    # origin, the torso by (yaw, pitch, roll) about the hip midpoint.
    spec = HARD_SEQUENCES[name]
    torso = sample(spec, np.arange(hard[name].frames) / 30.0).torso
    az, el = np.deg2rad(spec.camera.azimuth_deg), np.deg2rad(spec.camera.elevation_deg)
    rig = rot_z(np.array(az)) @ np.array(
        [[np.cos(el), 0.0, -np.sin(el)], [0.0, 1.0, 0.0], [np.sin(el), 0.0, np.cos(el)]]
    )
    expected = R_CAMERA_TO_ROBOT.T @ rig.T @ torso_rotation(torso)
    np.testing.assert_allclose(authored, expected, atol=1e-12)


def test_held_torso_angles_are_what_the_spec_says(hard: dict[str, Observations]) -> None:
    def yaw_pitch_roll(name: str, time_s: float) -> np.ndarray:
        # Body-frame torso rotation (frontal cameras only): camera axes back to body axes.
        R = R_CAMERA_TO_ROBOT @ _torso_from_truth(_motion(hard[name]))[_frame(time_s)]
        yaw = np.arctan2(R[1, 0], R[0, 0])
        pitch = np.arcsin(-R[2, 0])
        roll = np.arctan2(R[2, 1], R[2, 2])
        return np.rad2deg([yaw, pitch, roll])

    np.testing.assert_allclose(yaw_pitch_roll("turned_meeting", 0.0), [-35, 8, 0], atol=1e-9)
    np.testing.assert_allclose(yaw_pitch_roll("turned_meeting", 3.2), [-35, 8, 0], atol=1e-9)
    np.testing.assert_allclose(yaw_pitch_roll("lean_forward_can", 2.0), [0, 25, 0], atol=1e-9)
    np.testing.assert_allclose(yaw_pitch_roll("turn_point_you", 1.6), [40, 0, 0], atol=1e-9)
    np.testing.assert_allclose(yaw_pitch_roll("turn_point_you", 3.6), [-30, 0, 0], atol=1e-9)
    np.testing.assert_allclose(yaw_pitch_roll("sweep_out_side", 2.0), [0, 0, 15], atol=1e-9)
    np.testing.assert_allclose(yaw_pitch_roll("box_turn", 2.5), [-30, 10, 8], atol=1e-9)
    # The true pelvis: its midpoint never moves, it turns with the yaw and stays level
    # under a lean (frontal cameras: body axes are the camera's, rotated).
    for name, yaw_deg in (("turned_meeting", -35.0), ("sweep_out_side", 0.0), ("box_turn", -30.0)):
        hips = _a(_motion(hard[name]).hips)
        pivot = body_to_camera(DIMS.hip_midpoint_body, HARD_SEQUENCES[name].camera)
        np.testing.assert_allclose(hips.mean(axis=1), np.broadcast_to(pivot, (len(hips), 3)))
        line = camera_to_robot(hips[:, LEFT] - hips[:, RIGHT])
        np.testing.assert_allclose(line[:, 2], 0.0, atol=EXACT)
        np.testing.assert_allclose(
            np.rad2deg(np.arctan2(-line[:, 0], line[:, 1])), yaw_deg, atol=1e-9
        )
    # A lean to the person's right puts the shoulder midpoint on the image left (camera
    # -x), and a forward lean brings it toward the camera.
    side = _motion(hard["sweep_out_side"]).shoulders.mean(axis=1)
    assert side[_frame(2.0), 0] < side[0, 0] - 0.1
    fwd = _motion(hard["lean_forward_can"]).shoulders.mean(axis=1)
    assert fwd[_frame(2.0), 2] < fwd[0, 2] - 0.15


def test_torso_carries_the_body_about_the_hip_midpoint() -> None:
    spec = HARD_SEQUENCES["box_turn"]
    s = sample(spec, np.arange(121) / 30.0)
    upright = forward_kinematics(s.arm, s.hand, DIMS)
    turned = turn_torso(upright, s.torso, DIMS)
    R = torso_rotation(s.torso)
    pivot = DIMS.hip_midpoint_body
    for part in ("neck", "nose", "shoulders", "elbows", "wrists", "hands"):
        before, after = getattr(upright, part), getattr(turned, part)
        extra = before.ndim - 2
        back = np.swapaxes(R, -1, -2).reshape(-1, *([1] * extra), 3, 3)
        undone = (back @ (after - pivot)[..., None])[..., 0] + pivot
        np.testing.assert_allclose(undone, before, atol=EXACT)
    np.testing.assert_allclose(
        turned.hand_rotations, R[:, None] @ upright.hand_rotations, atol=EXACT
    )
    # The pelvis turns with the yaw only and its midpoint (the pivot) stays put.
    np.testing.assert_allclose(
        turned.hips.mean(axis=1), np.broadcast_to(pivot, (121, 3)), atol=EXACT
    )
    yaw_only = rot_z(s.torso[:, 0])[:, None]
    np.testing.assert_allclose(
        turned.hips, pivot + (yaw_only @ (upright.hips - pivot)[..., None])[..., 0], atol=EXACT
    )
    assert np.ptp(np.rad2deg(s.torso[:, 1])) > 9 and np.ptp(np.rad2deg(s.torso[:, 2])) > 7


def test_oblique_cameras_see_the_person_from_the_side_and_above(
    hard: dict[str, Observations],
) -> None:
    observer = DemoObserver(sequence="hard")
    toward_camera = np.array([0.0, 0.0, -1.0])
    for name in ("side_camera_thank_you", "high_camera_work"):
        camera = HARD_SEQUENCES[name].camera
        az, el = np.deg2rad(camera.azimuth_deg), np.deg2rad(camera.elevation_deg)
        R0 = observer.torso_frames_camera(name)[0]  # frame 0: the torso is upright
        off_axis = _angle_deg(R0[:, 0], toward_camera)
        np.testing.assert_allclose(off_axis, np.rad2deg(np.arccos(np.cos(az) * np.cos(el))))
        np.testing.assert_allclose(R0[:, 2] @ toward_camera, np.sin(el), atol=1e-12)
        # The shoulder midpoint of the upright person keeps the frontal view's place.
        mid = _motion(hard[name]).shoulders[0].mean(axis=0)
        np.testing.assert_allclose(mid, [0.0, -0.2, 2.5], atol=1e-12)
    # From the person's right (azimuth < 0) the right shoulder is nearer the camera.
    shoulders = _motion(hard["side_camera_thank_you"]).shoulders
    assert np.all(shoulders[:, RIGHT, 2] < shoulders[:, LEFT, 2] - 0.15)


def test_hard_sequences_keep_the_body_in_view(hard: dict[str, Observations]) -> None:
    for name, obs in hard.items():
        m = _motion(obs)
        body = np.concatenate([m.shoulders, _a(m.hips), m.neck[:, None]], axis=1)
        assert in_image(body, obs.intrinsics, obs.image_size).all(), name
        assert (_a(obs.body_2d_conf)[:, CORE_BODY] == 1).all(), name
        seen = in_image(m.hands, obs.intrinsics, obs.image_size)
        assert seen.all() == (name not in OUT_OF_IMAGE), name


def test_hard_sequences_keep_arms_out_of_the_torso_and_hands_apart(
    hard: dict[str, Observations],
) -> None:
    s = np.linspace(0.0, 1.0, 6)[None, None, :, None]
    for name, obs in hard.items():
        m = _motion(obs)
        upper = m.shoulders[:, :, None] + s * (m.elbows - m.shoulders)[:, :, None]
        fore = m.elbows[:, :, None] + s * (m.wrists - m.elbows)[:, :, None]
        points = _in_torso(m, np.concatenate([upper[:, :, 2:], fore, m.hands], axis=2))
        x, y, z = points[..., 0], points[..., 1], points[..., 2]
        inside = (x < DIMS.chest_front) & (x > -0.12) & (np.abs(y) < 0.15)
        inside &= (z < -0.02) & (z > -DIMS.hip_drop)
        assert not inside.any(), name
        gap = np.linalg.norm(m.hands[:, LEFT, :, None] - m.hands[:, RIGHT, None], axis=-1)
        assert gap.min() > 0.03, name


def test_fists_at_face_start(hard: dict[str, Observations]) -> None:
    obs = hard["fists_at_face"]
    m = _motion(obs)
    nose = _a(obs.init_body_3d)[0, NOSE]  # exact perception: the true nose
    assert np.all(np.linalg.norm(m.wrists[0] - nose, axis=-1) < 0.2)
    assert np.all(np.linalg.norm(m.hands[0].mean(axis=1) - nose, axis=-1) < 0.15)
    assert np.all(_in_torso(m, m.wrists)[0, :, 2] > 0.05)  # above the shoulder line
    held = _frame(1.1)
    np.testing.assert_allclose(m.hands[:held], m.hands[:1].repeat(held, 0), atol=EXACT)
    assert all(set(side[:held]) == {"fist"} for side in _states(obs))
    # Later the arms rest at the sides, exactly the paper sequences' relaxed start (same
    # frontal camera and upright torso), for the last 0.8 s.
    rest = _motion(DemoObserver().observe("person"))
    start = _frame(3.0)
    for part in ("elbows", "wrists", "hands"):
        late = getattr(m, part)[start:]
        np.testing.assert_allclose(late, np.broadcast_to(getattr(rest, part)[0], late.shape))
    assert obs.frames - start >= 24
    palms = palm_frames(m.hands)
    rel = np.swapaxes(palms[0], -1, -2) @ palms[-1]
    angle = np.rad2deg(np.arccos(np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))
    assert np.all(angle > 60.0)  # frame 0's palms are far from the rest palms


def test_straight_arms_are_straight_and_swept(hard: dict[str, Observations]) -> None:
    for name in ("straight_arms_sweep", "sweep_out_side"):
        m = _motion(hard[name])
        geo = arm_geometry(
            _in_torso(m, m.shoulders), _in_torso(m, m.elbows), _in_torso(m, m.wrists)
        )
        assert np.rad2deg(geo.flexion_rad).max() < 15.0, name
        wrists = _in_torso(m, m.wrists)
        reach = np.linalg.norm(wrists - _in_torso(m, m.shoulders), axis=-1).max(axis=0)
        assert reach[RIGHT] > 0.54, name  # held out at full length
        # Swept: the arm direction turns by more than 70 deg while held out.
        out = geo.upper_arm[:, RIGHT]
        held_out = out[:, 2] > -0.5
        assert _angle_deg(out[held_out][:, None], out[held_out][None]).max() > 70.0, name


def test_box_is_held_between_close_hands(hard: dict[str, Observations]) -> None:
    m = _motion(hard["box_turn"])
    holding = slice(_frame(1.1), _frame(3.1) + 1)
    separation = np.linalg.norm(m.wrists[holding, LEFT] - m.wrists[holding, RIGHT], axis=-1)
    assert separation.min() >= 0.10 and separation.max() <= 0.20
    palms = palm_frames(m.hands[holding])  # palm normals (z) face each other
    facing = np.sum(palms[:, LEFT, :, 2] * palms[:, RIGHT, :, 2], axis=-1)
    assert np.all(facing > 0.7)  # the left frame's z is its dorsal normal: parallel
    heights = _in_torso(m, m.wrists)[holding, :, 2]
    assert np.ptp(heights[:, LEFT] - heights[:, RIGHT]) > 0.1  # the box is tilted both ways


@pytest.mark.parametrize("perception", ["exact", "realistic"])
@pytest.mark.parametrize("name", OUT_OF_IMAGE)
def test_points_outside_the_image_are_unseen(name: str, perception: str) -> None:
    obs = DemoObserver(sequence=name, perception=perception).observe(name)
    m = _motion(obs)
    hand_in = in_image(m.hands, obs.intrinsics, obs.image_size)  # (T, H, 21)
    body_true = np.stack([m.shoulders, m.elbows, m.wrists], axis=2)  # (T, H, 3, 3)
    body_in = in_image(body_true, obs.intrinsics, obs.image_size)
    w, h = obs.image_size
    uv = m.hands @ obs.intrinsics.T
    uv = uv[..., :2] / uv[..., 2:]
    outside = (uv[..., 0] < 0) | (uv[..., 0] >= w) | (uv[..., 1] < 0) | (uv[..., 1] >= h)
    np.testing.assert_array_equal(hand_in, ~outside)
    # Hands leave the image for a while: a whole hand out for at least 0.5 s on end.
    whole_out = (~hand_in).all(axis=-1)
    longest = max(
        max((len(run) for run in "".join("x" if o else " " for o in col).split()), default=0)
        for col in whole_out.T
    )
    assert longest >= 15
    hand_2d, hand_2d_conf = _a(obs.hand_2d), _a(obs.hand_2d_conf)
    local, local_conf, init = _a(obs.hand_local_3d), _a(obs.hand_local_conf), _a(obs.init_hand_3d)
    assert np.isnan(hand_2d[~hand_in]).all() and (hand_2d_conf[~hand_in] == 0).all()
    assert np.isnan(local[~hand_in]).all() and np.isnan(init[~hand_in]).all()
    assert (local_conf[(~hand_in).any(axis=-1)] == 0).all()
    conf = _a(obs.body_2d_conf)
    wrists_idx = [BODY_KEYPOINTS.index("left_wrist"), BODY_KEYPOINTS.index("right_wrist")]
    assert (conf[:, wrists_idx][~body_in[:, :, 2]] == 0).all()
    assert (~body_in[:, :, 2]).sum() >= 30  # some wrists are outside
    # Inside the image the hand is seen: exactly (exact) or as the tracker saw it.
    if perception == "exact":
        np.testing.assert_allclose(hand_2d[hand_in], uv[hand_in], atol=1e-9)
        assert (hand_2d_conf[hand_in] == 1).all()
        np.testing.assert_allclose(init[hand_in], m.hands[hand_in], atol=EXACT)
        assert (local_conf[hand_in.all(axis=-1)] == 1).all()
        assert (conf[:, wrists_idx][body_in[:, :, 2]] == 1).all()
    else:
        tracked = hand_2d_conf > 0
        assert tracked[hand_in].mean() > 0.9  # the simulated tracker's misses only
        assert np.isfinite(hand_2d[tracked]).all() and np.isfinite(init[hand_in]).all()
        assert (conf[:, wrists_idx][body_in[:, :, 2]] > 0).all()
    # The truth keeps every point.
    assert np.isfinite(m.hands).all() and m.hand_valid.all()
    assert any("outside the image" in note for note in obs.notes)


def test_hard_sequences_are_deterministic_for_a_seed() -> None:
    def run(seed: int) -> Observations:
        return DemoObserver(sequence="hard", perception="realistic", seed=seed).observe(
            "hands_above_frame"
        )

    a, b, c = run(5), run(5), run(6)
    for name in ("init_body_3d", "init_hand_3d", "body_2d", "hand_2d", "hand_local_3d"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))  # NaN == NaN here
    np.testing.assert_array_equal(_a(a.hand_2d_conf), _a(b.hand_2d_conf))
    assert not np.array_equal(_a(a.init_body_3d), _a(c.init_body_3d))
    # Generating alongside other sequences does not change a sequence's draws.
    alone = DemoObserver(sequence="box_turn", perception="realistic", seed=5).observe("box_turn")
    among = DemoObserver(sequence="everything", perception="realistic", seed=5).observe("box_turn")
    assert _fingerprint(alone) == _fingerprint(among)


def test_hard_grasps(hard: dict[str, Observations]) -> None:
    observer = DemoObserver(sequence="hard")
    for name, torso_check in (
        ("grasp_turned_right", lambda t: t[0] <= -30),
        ("grasp_leaning_left", lambda t: t[1] >= 20),
    ):
        obs = hard[name]
        truth = _truth(obs)
        spec = HARD_SEQUENCES[name]
        assert truth.kind == "grasp" and spec.grasp_side is not None
        side = spec.grasp_side
        onset = truth.grasp_onset_frame
        assert onset is not None and 20 < onset < obs.frames - 10
        states = _states(obs)[side]
        assert set(states[:onset]) == {"open"} and set(states[onset:]) == {"grasp"}
        obj = truth.object_position_camera
        assert obj is not None
        palm = truth.motion.hands[-1, side, [0, 5, 9, 13, 17]].mean(axis=0)
        assert 0.02 < np.linalg.norm(obj - palm) < 0.08, name
        # The torso is turned / leaning at the onset and still from then on, so the
        # held object does not move.
        torso = np.rad2deg(sample(spec, np.arange(obs.frames) / 30.0).torso)
        assert torso_check(torso[onset]), name
        frames = observer.torso_frames_camera(name)
        np.testing.assert_allclose(
            frames[onset:], np.broadcast_to(frames[-1], frames[onset:].shape)
        )
        # In the torso frame the object is in front of the person.
        local = _in_torso(truth.motion, np.broadcast_to(obj, (obs.frames, 3)))[-1]
        assert local[0] > 0.3 and local[2] < -0.2, name
