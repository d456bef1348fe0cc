"""Temporal metrics on analytic sequences, and the basic validity checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from retarget_framework.metrics_temporal import (
    temporal_metrics,
    temporal_nan_reasons,
    validation_basic,
)

ARM = slice(0, 2)
KEYS = (
    "temporal.max_joint_step_deg_before",
    "temporal.max_joint_step_deg",
    "temporal.p95_second_diff_deg_before",
    "temporal.p95_second_diff_deg",
    "temporal.max_second_diff_deg_before",
    "temporal.max_second_diff_deg",
    "temporal.p95_joint_step_deg_before",
    "temporal.p95_joint_step_deg",
)


def _quadratic(a_rad: float, frames: int = 20) -> np.ndarray:
    """Two arm joints q = a t² and a 3rd (hand) column with huge jumps that must be ignored."""
    t = np.arange(frames, dtype=np.float64)
    hand = np.where(t % 2 == 0, 0.0, 1.5)
    return np.column_stack([a_rad * t**2, -a_rad * t**2, hand])


def test_quadratic_second_difference_is_2a_exactly() -> None:
    a = np.radians(0.5)  # q_t = a t², a = 0.5 deg/frame²
    frames = 20
    m = temporal_metrics(_quadratic(a, frames), _quadratic(a, frames), ARM)
    assert set(m) == set(KEYS)
    assert m["temporal.p95_second_diff_deg"] == pytest.approx(1.0, abs=1e-9)
    assert m["temporal.max_second_diff_deg"] == pytest.approx(1.0, abs=1e-9)
    # largest step: a((T-1)² - (T-2)²) = a(2T-3)
    assert m["temporal.max_joint_step_deg"] == pytest.approx(0.5 * (2 * frames - 3), abs=1e-9)
    # steps a(2t+1), t = 0..T-2, of both joints: numpy's linear-interpolated percentile
    steps = np.degrees(a) * (2 * np.arange(frames - 1) + 1)
    expected = np.percentile(np.concatenate([steps, steps]), 95)
    assert m["temporal.p95_joint_step_deg"] == pytest.approx(expected, abs=1e-9)


def test_before_and_after_are_kept_apart() -> None:
    before = _quadratic(np.radians(2.0))
    after = _quadratic(np.radians(0.5))
    m = temporal_metrics(before, after, ARM)
    assert m["temporal.max_second_diff_deg_before"] == pytest.approx(4.0)
    assert m["temporal.max_second_diff_deg"] == pytest.approx(1.0)


def test_linear_ramp_has_zero_second_difference_and_constant_step() -> None:
    q = np.column_stack([np.radians(3.0) * np.arange(10.0), np.zeros(10)])
    m = temporal_metrics(q, q, slice(0, 2))
    assert m["temporal.max_joint_step_deg"] == pytest.approx(3.0)
    assert m["temporal.max_second_diff_deg"] == pytest.approx(0.0, abs=1e-12)


def test_p95_ignores_a_single_spike_but_max_does_not() -> None:
    q = np.zeros((101, 1))
    q[50, 0] = np.radians(1.0)  # a single spike: second differences 1, -2, 1 deg
    m = temporal_metrics(q, q, slice(0, 1))
    assert m["temporal.max_second_diff_deg"] == pytest.approx(2.0)
    assert m["temporal.p95_second_diff_deg"] == pytest.approx(0.0)
    assert m["temporal.max_joint_step_deg"] == pytest.approx(1.0)


@pytest.mark.parametrize(("frames", "step_defined"), [(0, False), (1, False), (2, True)])
def test_short_sequences_are_nan_with_reasons(frames: int, step_defined: bool) -> None:
    q = np.zeros((frames, 3))
    m = temporal_metrics(q, q, ARM)
    assert math.isnan(m["temporal.p95_second_diff_deg"])
    assert math.isnan(m["temporal.max_second_diff_deg_before"])
    assert math.isnan(m["temporal.max_joint_step_deg"]) != step_defined
    reasons = temporal_nan_reasons(frames, frames, arm_joints=2)
    assert {k for k, v in m.items() if math.isnan(v)} == set(reasons)
    assert all(str(frames) in r for r in reasons.values())


def test_three_frames_define_everything() -> None:
    q = np.zeros((3, 3))
    assert not any(math.isnan(v) for v in temporal_metrics(q, q, ARM).values())
    assert temporal_nan_reasons(3, 3, arm_joints=2) == {}


def test_validation_counts_entries_outside_limits() -> None:
    lower, upper = np.array([-1.0, 0.0]), np.array([1.0, 2.0])
    q = np.array([[0.0, 1.0], [1.0 + 1e-12, 2.5], [-1.5, -0.1], [1.0, 2.0]])
    v = validation_basic(q, lower, upper)
    assert v == {"validation.finite": 1.0, "validation.joint_limit_violations": 3}


def test_validation_flags_non_finite() -> None:
    q = np.array([[0.0, np.nan]])
    v = validation_basic(q, np.array([-1.0, -1.0]), np.array([1.0, 1.0]))
    assert v["validation.finite"] == 0.0
    assert v["validation.joint_limit_violations"] == 0
