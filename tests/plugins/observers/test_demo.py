"""The demo observer: synthetic sequences with ground truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pluggy
import pytest

from retarget_framework.errors import ConfigError
from retarget_framework.geometry import arm_geometry, camera_to_robot, palm_frames
from retarget_framework.plugins import hookspecs
from retarget_framework.types import (
    HAND_INDEX,
    HAND_LITTLE,
    HAND_MIDDLE,
    HAND_RING,
    HAND_THUMB,
    LEFT,
    RIGHT,
    GroundTruth,
    HumanMotion,
    Observations,
)
from retarget_plugins.observers.demo import (
    HAND_STATES,
    SEQUENCES,
    DemoObserver,
    DemoObserverConfig,
)
from retarget_plugins.observers.demo.sequences import HANDSHAPES, REST_HOLD_S
from retarget_plugins.observers.demo.skeleton import BodyDimensions, hand_landmarks_local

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
    for name in ("all", "person", "thank_you", "grasp_right_mid"):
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
