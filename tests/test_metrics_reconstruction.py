"""Reconstruction and ground-truth metrics: analytic cases."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from retarget_framework.metrics_reconstruction import (
    TRUTH_KEYS,
    hand_accelerations_mm,
    reconstruction_metrics,
    truth_metrics,
    weighted_percentile,
)
from retarget_framework.types import HumanMotion, Observations
from retarget_plugins.observers.demo import DemoObserver


@pytest.fixture(scope="module")
def exact() -> Observations:
    return DemoObserver(sequence="good", perception="exact").observe("good")


def _shifted(motion: HumanMotion, offset: np.ndarray) -> HumanMotion:
    return dataclasses.replace(
        motion,
        shoulders=motion.shoulders + offset,
        elbows=motion.elbows + offset,
        wrists=motion.wrists + offset,
        hands=motion.hands + offset,
    )


def test_weighted_percentile_matches_repetition() -> None:
    values = np.array([3.0, 1.0, 2.0, 10.0])
    weights = np.array([1.0, 2.0, 1.0, 0.0])  # 1, 1, 2, 3: the weight-0 value never counts
    assert weighted_percentile(values, weights, 50) == 1.0
    assert weighted_percentile(values, weights, 95) == 3.0
    assert np.isnan(weighted_percentile(values, np.zeros(4), 50))


def test_truth_errors_are_the_offset(exact: Observations) -> None:
    assert exact.truth is not None
    truth = exact.truth.motion
    m, reasons = truth_metrics(truth, exact.truth)
    assert reasons == {} and all(m[k] == 0.0 for k in TRUTH_KEYS)
    m, _ = truth_metrics(_shifted(truth, np.array([0.0, 0.003, 0.004])), exact.truth)
    for key in TRUTH_KEYS:
        assert m[key] == pytest.approx(5.0)  # [mm]
    m, reasons = truth_metrics(truth, None)
    assert all(np.isnan(m[k]) for k in TRUTH_KEYS) and set(reasons) == set(TRUTH_KEYS)


def test_hand_2d_error_of_a_pixel_offset(exact: Observations) -> None:
    assert exact.truth is not None and exact.hand_2d is not None
    truth = exact.truth.motion
    m, _ = reconstruction_metrics(truth, exact)
    assert m["reconstruction.hand_2d_px_mean"] == pytest.approx(0.0, abs=1e-9)
    assert m["reconstruction.local_3d_mean"] == pytest.approx(0.0, abs=1e-9)
    obs = dataclasses.replace(exact, hand_2d=exact.hand_2d + np.array([3.0, 4.0]))
    m, _ = reconstruction_metrics(truth, obs)
    assert m["reconstruction.hand_2d_px_mean"] == pytest.approx(5.0)
    assert m["reconstruction.hand_2d_px_p95"] == pytest.approx(5.0)


def test_unobserved_landmarks_do_not_count(exact: Observations) -> None:
    assert exact.truth is not None and exact.hand_2d is not None
    hand_2d = exact.hand_2d.copy()
    conf = np.ones(hand_2d.shape[:3])
    hand_2d[:10] += 50.0  # wrong, but reported with zero confidence
    conf[:10] = 0.0
    hand_2d[10:12] = np.nan  # missed
    obs = dataclasses.replace(exact, hand_2d=hand_2d, hand_2d_conf=conf)
    m, _ = reconstruction_metrics(exact.truth.motion, obs)
    assert m["reconstruction.hand_2d_px_mean"] == pytest.approx(0.0, abs=1e-9)


def test_local_residual_ignores_scale_and_translation(exact: Observations) -> None:
    assert exact.truth is not None and exact.hand_local_3d is not None
    obs = dataclasses.replace(exact, hand_local_3d=1.3 * exact.hand_local_3d)
    m, _ = reconstruction_metrics(_shifted(exact.truth.motion, np.array([0.1, 0, 0])), obs)
    assert m["reconstruction.local_3d_mean"] == pytest.approx(0.0, abs=1e-9)


def test_accelerations_of_a_parabola() -> None:
    T = 12
    a = 0.004  # [m/frame²]
    t = np.arange(T, dtype=np.float64)
    hands = np.zeros((T, 2, 21, 3))
    hands[..., 0] = (0.5 * a * t**2)[:, None, None]
    hands[..., 2] = 2.0
    zeros = np.zeros((T, 2, 3))
    motion = HumanMotion(
        "parabola", 30.0, zeros, zeros, hands[:, :, 0], hands,
        np.ones(T, bool), np.ones((T, 2), bool),
    )  # fmt: skip
    acc = hand_accelerations_mm(motion)
    assert acc.shape == ((T - 2) * 2 * 21,)
    np.testing.assert_allclose(acc, 4.0)
    invalid = dataclasses.replace(motion, valid=np.r_[np.zeros(T - 2, bool), True, True])
    assert hand_accelerations_mm(invalid).size == 0
