"""``hands.*`` metrics: known values and the NaN reasons."""

from __future__ import annotations

import math

import numpy as np
import pytest

from retarget_framework.metrics_hands import decoded_run_lengths, hand_metrics
from retarget_framework.types import GroundTruth, HandCommands, HumanMotion

FPS = 10.0


def _commands(states, raw, onset=None) -> HandCommands:
    T = len(states[0])
    return HandCommands(
        channels=np.zeros((T, 2, 6)), states_raw=raw, states=states, grasp_onset_frame=onset
    )


def _truth(states, onset=None, kind="sign") -> GroundTruth:
    T = len(states[0])
    z = np.zeros((T, 2, 3))
    motion = HumanMotion(
        sequence="t",
        fps=FPS,
        shoulders=z,
        elbows=z,
        wrists=z,
        hands=np.zeros((T, 2, 21, 3)),
        valid=np.ones(T, bool),
        hand_valid=np.ones((T, 2), bool),
    )
    return GroundTruth(motion=motion, hand_states=states, grasp_onset_frame=onset, kind=kind)


def test_known_values() -> None:
    truth = (("open",) * 10, ("open",) * 5 + ("grasp",) * 5)
    decoded = (("open",) * 10, ("open",) * 6 + ("grasp",) * 4)
    raw = (("open", "fist") * 5, decoded[1])
    m, reasons = hand_metrics(_commands(decoded, raw, onset=6), _truth(truth, onset=5), FPS, 3, 1)
    assert m["hands.state_accuracy"] == pytest.approx(19 / 20)
    assert m["hands.switches_per_s_raw"] == pytest.approx((9 + 1) / 1.0)  # 10 frames = 1 s
    assert m["hands.switches_per_s"] == pytest.approx(1.0)
    assert m["hands.grasp_onset_frame"] == 6.0
    assert m["hands.grasp_onset_error_frames"] == 1.0
    assert m["hands.clearance_adjusted_frames"] == 3.0
    assert m["hands.clearance_infeasible_frames"] == 1.0
    assert reasons == {}


def test_undefined_metrics_are_nan_with_a_reason() -> None:
    states = (("open",) * 4, ("fist",) * 4)
    m, reasons = hand_metrics(_commands(states, None), None, FPS)
    for key in (
        "hands.state_accuracy",
        "hands.switches_per_s_raw",
        "hands.grasp_onset_frame",
        "hands.grasp_onset_error_frames",
        "hands.clearance_adjusted_frames",
    ):
        assert math.isnan(m[key]) and reasons[key]
    assert m["hands.switches_per_s"] == 0.0
    m, reasons = hand_metrics(_commands(states, states), _truth(states, onset=2), FPS)
    assert "none was detected" in reasons["hands.grasp_onset_error_frames"]


def test_run_lengths() -> None:
    assert decoded_run_lengths(["a", "a", "b", "a", "a", "a"]) == [2, 1, 3]
    assert decoded_run_lengths([]) == []
