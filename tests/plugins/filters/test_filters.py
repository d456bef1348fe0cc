"""Gaussian conditioning, linear resampling and the identity filter."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from hydra.utils import instantiate
from omegaconf import OmegaConf

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.metrics_temporal import temporal_metrics
from retarget_framework.types import RobotTrajectory
from retarget_plugins.filters.smoothing import (
    GaussianFilter,
    IdentityFilter,
    ResampleFilter,
    config_entries,
    gaussian_kernel,
)

NAMES = ("arm_a", "arm_b", "hand_a")
LOWER = np.array([-2.0, -2.0, 0.0])
UPPER = np.array([2.0, 2.0, 1.5])


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


def _robot(names: tuple[str, ...] = NAMES) -> Any:
    """Stand-in exposing what filters read from RobotKinematics."""
    return SimpleNamespace(command_names=names, lower=LOWER, upper=UPPER)


def _trajectory(q: np.ndarray, fps: float = 30.0, hand_states: Any = None) -> RobotTrajectory:
    T = q.shape[0]
    return RobotTrajectory(
        sequence="toy",
        q=q,
        names=NAMES,
        fps=fps,
        t=np.arange(T) / fps,
        residual=np.arange(T, dtype=np.float64),
        hand_states=hand_states,
    )


@pytest.mark.parametrize(("sigma", "truncate"), [(1.25, 3.0), (0.5, 4.0), (3.0, 2.0)])
def test_kernel_is_normalised_symmetric_and_truncated(sigma: float, truncate: float) -> None:
    g = gaussian_kernel(sigma, truncate)
    K = math.ceil(truncate * sigma)
    assert g.shape == (2 * K + 1,)
    assert g.sum() == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_array_equal(g, g[::-1])
    assert np.argmax(g) == K
    assert g[K + 1] / g[K] == pytest.approx(math.exp(-1 / (2 * sigma**2)))


def test_default_kernel_matches_paper() -> None:
    f = GaussianFilter()
    assert f.sigma_frames == 1.25 and f.kernel.shape == (9,)  # K = ceil(3 * 1.25) = 4


@pytest.mark.parametrize("mode", ["nearest", "reflect"])
def test_constant_is_preserved_without_edge_droop(mode: str) -> None:
    q = np.tile([0.7, -1.3, 1.2], (25, 1))
    out = GaussianFilter(mode=mode).apply(_trajectory(q), _robot())
    np.testing.assert_allclose(out.q, q, atol=1e-12)


def test_linear_ramp_is_preserved_in_the_interior() -> None:
    T = 40
    ramp = np.linspace(-1.0, 1.0, T)
    q = np.column_stack([ramp, -ramp, 0.5 + 0.5 * ramp])
    f = GaussianFilter()
    K = (f.kernel.size - 1) // 2
    out = f.apply(_trajectory(q), _robot())
    np.testing.assert_allclose(out.q[K:-K], q[K:-K], atol=1e-12)


def test_smooths_noise_and_all_commands(rng: np.random.Generator) -> None:
    T = 200
    smooth = 0.5 * np.sin(np.linspace(0, 4 * np.pi, T))
    q = np.column_stack([smooth, smooth, 0.75 + 0.5 * smooth])
    q += rng.normal(scale=0.05, size=q.shape)
    out = GaussianFilter().apply(_trajectory(q), _robot())
    m = temporal_metrics(q, out.q, slice(0, 2))
    assert m["temporal.max_second_diff_deg"] < 0.3 * m["temporal.max_second_diff_deg_before"]
    hand_before = np.abs(np.diff(q[:, 2], 2)).max()
    hand_after = np.abs(np.diff(out.q[:, 2], 2)).max()
    assert hand_after < 0.3 * hand_before  # hand channels are filtered too


def test_output_stays_within_limits(rng: np.random.Generator) -> None:
    q = np.clip(rng.normal(scale=2.0, size=(100, 3)), LOWER, UPPER)
    q[:, 2] = np.where(np.arange(100) % 2, 1.5, 0.0)  # hand flipping at its limits
    out = GaussianFilter(sigma_frames=2.0).apply(_trajectory(q), _robot())
    assert np.all(out.q >= LOWER) and np.all(out.q <= UPPER)
    assert out.q.shape == q.shape and out.names == NAMES


def test_gaussian_keeps_provenance() -> None:
    traj = _trajectory(np.zeros((5, 3)), hand_states=(("open",) * 5, ("fist",) * 5))
    out = GaussianFilter().apply(traj, _robot())
    assert out.hand_states == traj.hand_states
    np.testing.assert_array_equal(out.t, traj.t)
    np.testing.assert_array_equal(out.residual, traj.residual)


def test_gaussian_rejects_non_finite_naming_frame_and_command() -> None:
    q = np.zeros((6, 3))
    q[4, 1] = np.nan
    with pytest.raises(InputError, match=r"'arm_b' at frame 4"):
        GaussianFilter().apply(_trajectory(q), _robot())


def test_command_mismatch_is_an_error() -> None:
    with pytest.raises(InputError, match="robot expects"):
        GaussianFilter().apply(_trajectory(np.zeros((3, 3))), _robot(("x", "y", "z")))


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: GaussianFilter(sigma_frames=-1), "filter.sigma_frames must be > 0, got -1"),
        (lambda: GaussianFilter(sigma_frames=0.0), "filter.sigma_frames"),
        (lambda: GaussianFilter(truncate=0.0), "filter.truncate"),
        (lambda: GaussianFilter(mode="constant"), "filter.mode must be one of"),
        (lambda: ResampleFilter(fps=0.0), "resample.fps must be > 0"),
        (lambda: ResampleFilter(fps=float("nan")), "resample.fps"),
        (lambda: ResampleFilter(speed=-2.0), "resample.speed must be > 0"),
        # Degenerate settings that ran (minutes, gigabytes) or raised a bare MemoryError:
        (lambda: ResampleFilter(fps=1e6), r"resample.fps=1e\+06 is above 10000"),
        (lambda: ResampleFilter(speed=1e9), r"resample.speed=1e\+09 is outside \[0.001, 1000\]"),
        (lambda: GaussianFilter(sigma_frames=1e9), "sigma_frames <= 10000"),
    ],
)
def test_invalid_parameters_name_the_option(build: Any, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        build()


def test_resample_doubling_fps_doubles_frames_and_keeps_endpoints() -> None:
    T = 11
    q = np.column_stack([np.linspace(0, 1, T), np.linspace(1, -1, T), np.full(T, 0.3)])
    out = ResampleFilter(fps=60.0).apply(_trajectory(q, fps=30.0), _robot())
    assert out.frames == 2 * T and out.fps == 60.0
    np.testing.assert_allclose(out.q[0], q[0])
    np.testing.assert_allclose(out.q[-1], q[-1])
    np.testing.assert_allclose(np.diff(out.t), 1 / 60.0)
    # in-between frames are midpoints of their neighbours (linear interpolation)
    np.testing.assert_allclose(out.q[1:-1:2], 0.5 * (q[:-1] + q[1:]), atol=1e-12)
    np.testing.assert_allclose(out.q[0:-1:2], q, atol=1e-12)


def test_resample_speed_two_halves_frames_at_same_fps() -> None:
    T = 20
    q = np.column_stack([np.linspace(0, 1, T), np.zeros(T), np.zeros(T)])
    out = ResampleFilter(speed=2.0).apply(_trajectory(q), _robot())
    assert out.frames == T // 2 and out.fps == 30.0
    np.testing.assert_allclose(out.q[:, 0], q[::2, 0], atol=1e-12)


def test_resample_takes_nearest_labels() -> None:
    T = 4
    states = (("a", "b", "c", "d"), ("w", "x", "y", "z"))
    out = ResampleFilter(fps=60.0).apply(
        _trajectory(np.zeros((T, 3)), hand_states=states), _robot()
    )
    assert out.hand_states is not None
    assert len(out.hand_states[0]) == out.frames == len(out.residual)
    assert set(out.hand_states[0]) == set(states[0])
    assert out.hand_states[0][0] == "a" and out.hand_states[1][-1] == "z"
    assert set(out.residual) <= set(range(T))


def test_resample_single_frame() -> None:
    out = ResampleFilter(fps=90.0).apply(_trajectory(np.full((1, 3), 0.2)), _robot())
    assert out.frames == 3
    np.testing.assert_allclose(out.q, 0.2)


@pytest.mark.parametrize(
    ("resample", "message"),
    [
        # 106 frames at 30 fps collapsed to one (exit 0 before): refused, saying the bound.
        (ResampleFilter(fps=0.001), r"106 frames at 30 fps \(3.53 s\) would become 1 frame"),
        (ResampleFilter(speed=900.0), r"valid: resample.fps >= 509 at speed 900"),
        (ResampleFilter(fps=10_000.0, speed=0.001), "more than 2,000,000"),
    ],
)
def test_degenerate_resampling_is_refused_before_work(resample: Any, message: str) -> None:
    with pytest.raises(InputError, match=message):
        resample.planned_frames(106, 30.0)
    with pytest.raises(InputError, match=message):
        resample.apply(_trajectory(np.zeros((106, 3))), _robot())
    assert ResampleFilter(fps=60.0).planned_frames(106, 30.0) == 212
    assert IdentityFilter().planned_frames(106, 30.0) == 106


def test_identity_returns_the_same_trajectory() -> None:
    traj = _trajectory(np.zeros((3, 3)))
    assert IdentityFilter().apply(traj, _robot()) is traj


def test_config_entries_instantiate_their_filters() -> None:
    entries = {(e.group, e.name): e for e in config_entries()}
    assert set(entries) == {
        ("filter", "gaussian"),
        ("filter", "none"),
        ("resample", "resample"),
        ("resample", "none"),
    }
    expected = {
        ("filter", "gaussian"): GaussianFilter,
        ("filter", "none"): IdentityFilter,
        ("resample", "resample"): ResampleFilter,
        ("resample", "none"): IdentityFilter,
    }
    for key, entry in entries.items():
        cfg = OmegaConf.structured(entry.node)
        assert isinstance(instantiate(cfg), expected[key])
    cfg = OmegaConf.structured(entries[("filter", "gaussian")].node)
    cfg.sigma_frames = 2.5  # unfrozen: overridable
    assert instantiate(cfg).sigma_frames == 2.5
    cfg = OmegaConf.structured(entries[("resample", "resample")].node)
    cfg.fps = 120
    assert instantiate(cfg).fps == 120.0
