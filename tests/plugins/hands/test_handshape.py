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
from retarget_plugins.stages.reconstruction import Framewise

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
    from retarget_plugins.robots.haier_s01 import HaierS01

    robot = HaierS01(substitutes={"two": "one"}).kinematics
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


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"mode": "spell"}, "hands.mode"),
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
    from retarget_plugins.observers.video import VideoObserver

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
