"""``hands.*`` metrics: handshape accuracy, switching rates, grasp onset, clearance edits.

Definitions (per sequence):

- ``hands.state_accuracy``: fraction of (frame, hand) pairs whose decoded state equals
  the ground-truth state (demo observer); NaN without ground truth.
- ``hands.switches_per_s_raw`` / ``hands.switches_per_s``: state changes per second,
  summed over both hands, of the per-frame classifier and of the decoded sequence.
- ``hands.grasp_onset_frame``: first frame of the detected grasp state; NaN when no
  grasp was detected. ``hands.grasp_onset_error_frames``: its absolute difference from
  the ground-truth onset.
- ``hands.clearance_adjusted_frames``: frames whose arm pose the clearance stage changed;
  ``hands.clearance_infeasible_frames``: frames still closer than the margin after it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np

from retarget_framework.types import GroundTruth, HandCommands

NAN = float("nan")
States = tuple[tuple[str, ...], tuple[str, ...]]


def switches_per_second(states: States | None, fps: float) -> float:
    """State changes per second over both hands; NaN for ``None`` or a single frame."""
    if states is None:
        return NAN
    frames = len(states[0])
    if frames < 2:
        return NAN
    changes = sum(sum(a != b for a, b in itertools.pairwise(s)) for s in states)
    return changes / (frames / fps)


def state_accuracy(states: States, truth: Sequence[Sequence[str]]) -> float:
    """Fraction of (frame, hand) pairs where ``states`` equals ``truth``."""
    pairs = [
        (a, b)
        for side, ref in zip(states, truth, strict=True)
        for a, b in zip(side, ref, strict=True)
    ]
    return sum(a == b for a, b in pairs) / len(pairs) if pairs else NAN


def hand_metrics(
    hands: HandCommands,
    truth: GroundTruth | None,
    fps: float,
    clearance_adjusted: int | None = None,
    clearance_infeasible: int | None = None,
) -> tuple[dict[str, float], dict[str, str]]:
    """The ``hands.*`` metrics and the reasons for each NaN among them."""
    m: dict[str, float] = {}
    reasons: dict[str, str] = {}

    def nan(key: str, why: str) -> None:
        m[key] = NAN
        reasons[key] = why

    if hands.states is None:
        nan("hands.state_accuracy", "the hand adapter reports no hand states")
    elif truth is None or truth.hand_states is None:
        nan("hands.state_accuracy", "no ground-truth hand states (only the demo observer has them)")
    elif len(truth.hand_states[0]) != len(hands.states[0]):
        nan(
            "hands.state_accuracy",
            f"ground truth has {len(truth.hand_states[0])} frames, the hand states "
            f"{len(hands.states[0])}",
        )
    else:
        m["hands.state_accuracy"] = state_accuracy(hands.states, truth.hand_states)
    for key, states, what in (
        ("hands.switches_per_s_raw", hands.states_raw, "per-frame classifier states"),
        ("hands.switches_per_s", hands.states, "decoded states"),
    ):
        value = switches_per_second(states, fps)
        if math.isnan(value):
            nan(key, f"no {what} over two or more frames")
        else:
            m[key] = value
    if hands.grasp_onset_frame is None:
        nan("hands.grasp_onset_frame", "no grasp state was detected")
    else:
        m["hands.grasp_onset_frame"] = float(hands.grasp_onset_frame)
    if truth is None or truth.grasp_onset_frame is None:
        nan("hands.grasp_onset_error_frames", "no ground-truth grasp onset (not a demo grasp)")
    elif hands.grasp_onset_frame is None:
        nan("hands.grasp_onset_error_frames", "the ground truth has a grasp, none was detected")
    else:
        m["hands.grasp_onset_error_frames"] = float(
            abs(hands.grasp_onset_frame - truth.grasp_onset_frame)
        )
    counts: tuple[tuple[str, int | None], ...] = (
        ("hands.clearance_adjusted_frames", clearance_adjusted),
        ("hands.clearance_infeasible_frames", clearance_infeasible),
    )
    for key, count in counts:
        if count is None:
            nan(key, "the clearance stage measured no distances (clearance=none)")
        else:
            m[key] = float(count)
    return m, reasons


def decoded_run_lengths(states: Sequence[str]) -> list[int]:
    """Lengths of the runs of equal consecutive states [frames]."""
    if not states:
        return []
    arr = np.asarray(states)
    edges = np.flatnonzero(arr[1:] != arr[:-1]) + 1
    bounds = np.concatenate([[0], edges, [arr.size]])
    return [int(n) for n in np.diff(bounds)]
