"""``hands=handshape`` on the demo sequences (ground truth) and on a real video."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

from retarget_framework.errors import ConfigError
from retarget_framework.metrics_hands import (
    decoded_run_lengths,
    state_accuracy,
    switches_per_second,
)
from retarget_framework.types import HumanMotion, Observations
from retarget_plugins.hands.handshape import Handshape
from retarget_plugins.observers.demo import SEQUENCES, DemoObserver
from retarget_plugins.reconstruction.framewise import Framewise

MIN_ACCURACY = 0.95  # decoded state accuracy per demo sequence
MAX_ONSET_ERROR_FRAMES = 3
NOISY_M = 0.003  # frame-wise 3D landmark noise of the noisy demo [m]
VIDEO = Path(__file__).parents[4] / "shared/data/videos/hand_open_close.mp4"


@functools.cache
def _demo(sequence: str, noise_m: float = 0.0) -> tuple[Observations, HumanMotion]:
    obs = DemoObserver(noise_m=noise_m).observe(sequence)
    return obs, Framewise().reconstruct(obs)


@pytest.mark.parametrize("noise_m", [0.0, NOISY_M])
def test_demo_sequences_decode_to_the_true_states(haier, noise_m: float) -> None:
    adapter = Handshape()
    raw_switches, decoded_switches = [], []
    for name in SEQUENCES:
        obs, motion = _demo(name, noise_m)
        out = adapter.adapt(motion, haier)
        assert obs.truth is not None and obs.truth.hand_states is not None
        assert out.states is not None and out.states_raw is not None
        accuracy = state_accuracy(out.states, obs.truth.hand_states)
        assert accuracy >= MIN_ACCURACY, name
        # Viterbi never costs accuracy and never adds switches.
        assert accuracy >= state_accuracy(out.states_raw, obs.truth.hand_states) - 1e-12, name
        raw_switches.append(switches_per_second(out.states_raw, obs.fps))
        decoded_switches.append(switches_per_second(out.states, obs.fps))
        assert decoded_switches[-1] <= raw_switches[-1], name
        for side in out.states:
            assert min(decoded_run_lengths(side)) >= adapter.min_dwell_frames, name
        # mode=auto finds the sequence kind from the motion alone.
        assert (out.grasp_onset_frame is not None) == (obs.truth.kind == "grasp"), name
        if obs.truth.grasp_onset_frame is not None:
            assert out.grasp_onset_frame is not None
            error = abs(out.grasp_onset_frame - obs.truth.grasp_onset_frame)
            assert error <= MAX_ONSET_ERROR_FRAMES, name
    if noise_m > 0:
        # On noisy hands the per-frame classifier flickers and the decoder removes it.
        assert np.mean(decoded_switches) < 0.5 * np.mean(raw_switches)


def test_channels_are_the_robot_presets_of_the_decoded_states(haier) -> None:
    _, motion = _demo("name")
    out = Handshape().adapt(motion, haier)
    assert out.states is not None
    for side, spec in enumerate(haier.description.hands):
        expected = np.array([spec.preset(s) for s in out.states[side]])
        np.testing.assert_array_equal(out.channels[:, side], expected)
    assert {"two", "open"} <= set(out.states[1])


def test_substituted_states_use_the_substitute_and_say_so() -> None:
    from retarget_framework.robot_yaml import UrdfRobot
    from retarget_plugins.robots.haier_s01 import ROBOT_FILE

    robot = UrdfRobot(str(ROBOT_FILE), substitutes={"two": "one"}).kinematics
    _, motion = _demo("name")
    out = Handshape().adapt(motion, robot)
    assert out.states is not None
    frames = np.flatnonzero(np.asarray(out.states[1]) == "two")
    np.testing.assert_array_equal(
        out.channels[frames, 1],
        np.tile(robot.description.hands[1].presets["one"], (frames.size, 1)),
    )
    assert any("cannot form 'two'" in n for n in out.notes)


def test_sign_mode_never_decodes_grasp_and_grasp_mode_finds_it(haier) -> None:
    _, motion = _demo("grasp_right_mid")
    signed = Handshape(mode="sign").adapt(motion, haier)
    assert signed.states is not None and "grasp" not in set(signed.states[0] + signed.states[1])
    assert signed.grasp_onset_frame is None
    assert Handshape(mode="grasp").adapt(motion, haier).grasp_onset_frame is not None


def test_a_dwell_longer_than_the_sequence_is_warned_on_the_console_and_in_the_notes(
    haier, caplog: pytest.LogCaptureFixture
) -> None:
    _, motion = _demo("can")
    with caplog.at_level("WARNING"):
        out = Handshape(min_dwell_frames=motion.frames + 1).adapt(motion, haier)
    assert out.states is not None and all(len(set(s)) == 1 for s in out.states)
    said = [n for n in out.notes if "longer than the sequence" in n]
    assert len(said) == 1 and said[0] in caplog.text
    quiet = Handshape(min_dwell_frames=motion.frames).adapt(motion, haier)
    assert not any("longer than the sequence" in n for n in quiet.notes)


def test_unseen_hands_hold_their_state(haier) -> None:
    _, motion = _demo("can")
    hand_valid = motion.hand_valid.copy()
    hand_valid[40:50, 1] = False  # mid-fist, the tracker loses the right hand
    hands = motion.hands.copy()
    hands[40:50, 1] = hands[40:50, 1, :1]  # collapsed to the wrist
    import dataclasses

    lost = dataclasses.replace(motion, hands=hands, hand_valid=hand_valid)
    out = Handshape().adapt(lost, haier)
    assert out.states is not None and set(out.states[1][40:50]) == {"fist"}


@pytest.mark.parametrize(("unseen_state", "expected"), [(None, "open"), ("fist", "fist")])
def test_a_hand_not_seen_yet_or_any_more_holds_the_unseen_state(
    haier, unseen_state: str | None, expected: str
) -> None:
    """Never a state decoded from nothing: before the right hand is first seen, after it
    is last seen and in a long gap it holds the robot hand's reference state (or the
    option's); a short gap keeps the decoded state (test above)."""
    import dataclasses

    _, motion = _demo("can")
    hand_valid = motion.hand_valid.copy()
    hand_valid[:20, 1] = hand_valid[-15:, 1] = False
    hand_valid[40:70, 1] = False  # 30 frames: beyond the 15-frame bridge
    hands = motion.hands.copy()
    hands[~hand_valid[:, 1], 1] = hands[~hand_valid[:, 1], 1, :1]  # collapsed to the wrist
    lost = dataclasses.replace(motion, hands=hands, hand_valid=hand_valid)
    adapter = Handshape(unseen_state=unseen_state)
    out = adapter.adapt(lost, haier)
    assert out.states is not None
    right = np.asarray(out.states[1])
    for frames in (slice(0, 20), slice(40, 70), slice(-15, None)):
        assert set(right[frames]) == {expected}
    assert any("unseen in frames 0-19, 40-69" in n for n in out.notes)
    mask = adapter.unseen(hand_valid.astype(float))
    np.testing.assert_array_equal(mask[:, 1], ~hand_valid[:, 1])


def _reach(path_m: np.ndarray, fps: float = 30.0) -> HumanMotion:
    """A motion whose right wrist follows ``path_m`` (T, 3) relative to its shoulder."""
    T = path_m.shape[0]
    shoulders = np.tile(np.array([[0.2, 0.0, 2.0], [-0.2, 0.0, 2.0]]), (T, 1, 1))
    wrists = shoulders + np.array([0.0, 0.5, 0.0])
    wrists[:, 1] = shoulders[:, 1] + path_m
    elbows = 0.5 * (shoulders + wrists)
    hands = np.repeat(wrists[:, :, None], 21, axis=2)
    return HumanMotion(
        sequence="reach",
        fps=fps,
        shoulders=shoulders,
        elbows=elbows,
        wrists=wrists,
        hands=hands,
        valid=np.ones(T, dtype=bool),
        hand_valid=np.ones((T, 2), dtype=bool),
    )


def test_grasp_is_admitted_at_the_end_of_a_direct_decelerating_reach_only() -> None:
    T = 60
    s = np.linspace(0.0, 1.0, 40)
    profile = 10 * s**3 - 15 * s**4 + 6 * s**5  # minimum jerk: accelerates, decelerates
    start, goal = np.array([0.0, 0.5, 0.0]), np.array([0.0, 0.1, -0.4])
    reach = np.vstack([start + profile[:, None] * (goal - start), np.tile(goal, (T - 40, 1))])
    admitted = Handshape().grasp_admissible(_reach(reach))[:, 1]
    assert admitted[45:].all()  # arrived, slowed down, held
    assert not admitted[:25].any()  # on the way, at speed
    # A sign: the wrist swings out and back twice before stopping at the same place.
    swings = np.concatenate([profile, profile[::-1], profile])
    wander = (
        start
        + swings[:, None] * (goal - start)
        + np.outer(np.sin(np.linspace(0, 6 * np.pi, swings.size)), [0.25, 0.0, 0.0])
    )
    wander = np.vstack([wander, np.tile(wander[-1], (20, 1))])
    assert not Handshape().grasp_admissible(_reach(wander))[:, 1].any()


@pytest.mark.parametrize(("closes_at", "kept"), [(25, True), (80, False)])
def test_a_grasp_closing_long_after_the_arrival_is_refused(closes_at: int, kept: bool) -> None:
    """The wrist arrives (grasp admissible) at frame 20; a hand that closes 5 frames later
    grasps, one that closes 60 frames (2 s) later is decoded without ``grasp``."""
    from retarget_plugins.hands.prototypes import GRASP_STATE, STATES

    T, S = 100, len(STATES)
    grasp, one = STATES.index(GRASP_STATE), STATES.index("one")
    ll = np.full((T, 2, S), -20.0)
    ll[:, :, STATES.index("open")] = 0.0
    ll[closes_at:, 1, grasp] = 5.0
    ll[closes_at:, 1, one] = 3.0  # the next best reading of the closed hand
    allowed = np.ones((T, 2, S), dtype=bool)
    allowed[:, :, grasp] = False
    allowed[20:, 1, grasp] = True
    out = Handshape().decode_grasp(ll, np.ones((T, 2)), allowed, fps=30.0)
    states = out.decoded[:, 1]
    assert (states[closes_at + 2 :] == grasp).all() == kept
    if not kept:
        assert (states[closes_at + 2 :] == one).all()


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"mode": "spell"}, "hands.mode"),
        ({"grasp_window_s": 0.0}, "hands.grasp_window_s"),
        ({"unseen_state": "flat"}, "hands.unseen_state"),
        ({"bridge_frames": -1}, "hands.bridge_frames"),
        ({"max_path_ratio": 0.5}, "hands.max_path_ratio"),
        ({"slow_fraction": 0.0}, "hands.slow_fraction"),
        ({"switch_penalty": -1.0}, "switch_penalty"),
        ({"min_dwell_frames": 0}, "min_dwell_frames"),
        ({"approach_fraction": 0.0}, "approach_fraction"),
        ({"prototypes": {"flat": {}}}, "unknown state"),
    ],
)
def test_bad_options_raise_config_errors(options: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        Handshape(**options)


def _video_motion(obs: Observations) -> HumanMotion:
    """The video's hands on a fixed dummy body: a close-up shows no arms."""
    assert obs.hand_local_3d is not None and obs.hand_local_conf is not None
    T = obs.frames
    valid = (obs.hand_local_conf > 0) & np.all(np.isfinite(obs.hand_local_3d), axis=(2, 3))
    shoulders = np.broadcast_to(np.array([[0.2, 0.0, 2.5], [-0.2, 0.0, 2.5]]), (T, 2, 3)).copy()
    elbows = shoulders + np.array([0.0, 0.28, 0.0])
    wrists = elbows + np.array([0.0, 0.0, -0.26])
    local = np.where(valid[..., None, None], np.nan_to_num(obs.hand_local_3d), 0.0)
    return HumanMotion(
        sequence=obs.sequence,
        fps=obs.fps,
        shoulders=shoulders,
        elbows=elbows,
        wrists=wrists,
        hands=local + wrists[:, :, None],
        valid=np.ones(T, dtype=bool),
        hand_valid=valid,
    )


@pytest.mark.slow
def test_hand_open_close_video_decodes_two_fists(haier) -> None:
    from retarget_framework.plugins import options

    if "video" not in options("observer"):
        pytest.skip("the video observer (observer=video) is not installed")
    if not VIDEO.is_file():
        pytest.skip(f"{VIDEO} is not available")
    from retarget_plugins.observers.video.observer import VideoObserver

    observer = VideoObserver(path=str(VIDEO), require_body=False)
    obs = observer.observe(observer.sequences()[0])
    adapter = Handshape()
    out = adapter.adapt(_video_motion(obs), haier)
    assert out.states is not None
    right = np.asarray(out.states[1])
    fist = np.flatnonzero(right == "fist")
    # Two closings, around frames 255-280 and 605-620, and no fist anywhere else.
    first, second = fist[fist < 450], fist[fist >= 450]
    assert 250 <= first.min() <= 260 and 276 <= first.max() <= 285
    assert first.size == first.max() - first.min() + 1
    assert 600 <= second.min() <= 610 and second.max() >= 618
    assert second.size == second.max() - second.min() + 1
    # Open over the long open stretches; frames 13-31 show the thumb folded across the
    # palm (a "four"), so the first stretch starts after it.
    assert set(right[32:101]) == {"open"} and set(right[285:356]) == {"open"}
    assert min(decoded_run_lengths(list(right))) >= adapter.min_dwell_frames
