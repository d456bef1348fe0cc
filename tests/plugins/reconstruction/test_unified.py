"""``unified``: the joint optimisation recovers exact observations, beats the frame-wise
initialisation on realistic ones, stores a state that reproduces its landmarks, and is
selected and built by Hydra with the run's human model."""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest
import torch
from torch_camera import project

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.metrics_reconstruction import reconstruction_metrics, truth_metrics
from retarget_framework.types import HumanMotion, Observations
from retarget_plugins.human.rig.model import RigHumanModel
from retarget_plugins.observers.demo import DemoObserver
from retarget_plugins.reconstruction.configs import CAM_INCREMENTS, HAND_CONFIDENCE
from retarget_plugins.reconstruction.framewise import Framewise
from retarget_plugins.reconstruction.unified.evidence import (
    normalise_local,
    second_difference,
    smooth_root,
)
from retarget_plugins.reconstruction.unified.reconstructor import Unified
from retarget_plugins.reconstruction.unified.results import regenerate
from retarget_plugins.reconstruction.unified.windows import blend_weights, windows

SEQUENCE = "good"
FPS = 15.0  # half the demo rate: the same motion in half the frames (fast tests)
EXACT_HAND_PX = 1.0  # [px] exact observations: the rig differs from the demo skeleton
EXACT_FINGERTIP_MM = 20.0  # [mm] (its hand is another hand model; depth is from 2D scale)
REGENERATE_TOL_M = 1e-9
WINDOW_ACCURACY_RATIO = 1.1  # windowed vs one solve: hand 2D error and fingertip error


def _observe(perception: str) -> Observations:
    return DemoObserver(sequence=SEQUENCE, fps=FPS, perception=perception).observe(SEQUENCE)


@pytest.fixture(scope="module")
def exact() -> tuple[Observations, HumanMotion]:
    obs = _observe("exact")
    return obs, Unified(RigHumanModel()).reconstruct(obs)


@pytest.fixture(scope="module")
def realistic() -> tuple[Observations, HumanMotion]:
    obs = _observe("realistic")
    return obs, Unified(RigHumanModel()).reconstruct(obs)


def test_exact_observations_are_explained(exact: tuple[Observations, HumanMotion]) -> None:
    obs, motion = exact
    m, _ = reconstruction_metrics(motion, obs)
    t, _ = truth_metrics(motion, obs.truth)
    assert m["reconstruction.hand_2d_px_mean"] < EXACT_HAND_PX
    assert t["truth.fingertip_mm_mean"] < EXACT_FINGERTIP_MM


def test_params_are_the_papers_variables_and_reproduce_the_landmarks(
    exact: tuple[Observations, HumanMotion],
) -> None:
    obs, motion = exact
    T = obs.frames
    p = motion.params
    assert p["arms"].shape == (T, 2, 10)
    assert p["hands"].shape == (T, 2, 54)
    assert p[CAM_INCREMENTS].shape == (T, 3)
    assert p[HAND_CONFIDENCE].shape == (T, 2)
    # A fresh model regenerates the same landmarks from the params and the fitted shape.
    lm = regenerate(RigHumanModel(), p, motion.model_state)
    np.testing.assert_allclose(lm.hands.numpy(), motion.hands, atol=REGENERATE_TOL_M)
    np.testing.assert_allclose(lm.body[:, 5:7].numpy(), motion.wrists, atol=REGENERATE_TOL_M)


def test_realistic_observations_beat_the_framewise_initialisation(
    realistic: tuple[Observations, HumanMotion],
) -> None:
    obs, motion = realistic
    base = Framewise().reconstruct(obs)
    mu, _ = reconstruction_metrics(motion, obs)
    mb, _ = reconstruction_metrics(base, obs)
    for key in ("reconstruction.hand_2d_px_mean", "reconstruction.hand_2d_px_p95"):
        assert mu[key] < 0.6 * mb[key]
    assert mu["reconstruction.accel_mm_p95"] < mb["reconstruction.accel_mm_p95"]
    tu, _ = truth_metrics(motion, obs.truth)
    tb, _ = truth_metrics(base, obs.truth)
    assert tu["truth.fingertip_mm_mean"] < tb["truth.fingertip_mm_mean"]


def test_more_iterations_lower_the_objective() -> None:
    obs = _observe("realistic")
    notes = []
    for budget in (5, 40):
        motion = Unified(RigHumanModel(), arm_iterations=budget, hand_iterations=budget)
        notes.append(motion.reconstruct(obs).notes[-1])
    # "unified: objective a/b -> c/d": d is the final value of the hand stage.
    final = [float(n.rsplit("/", 1)[1]) for n in notes]
    assert final[1] < final[0]


def test_building_blocks() -> None:
    K = torch.tensor([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]], dtype=torch.float64)
    uv = project(torch.tensor([[0.2, -0.1, 2.0]], dtype=torch.float64), K)
    np.testing.assert_allclose(uv.numpy(), [[370.0, 215.0]])
    x = torch.arange(6, dtype=torch.float64) ** 2
    np.testing.assert_allclose(second_difference(x).numpy(), 2.0)
    hands = torch.randn(3, 21, 3, dtype=torch.float64)
    np.testing.assert_allclose(normalise_local(2.5 * hands + 1.0), normalise_local(hands))


@pytest.mark.parametrize(
    ("frames", "size", "overlap"), [(992, 512, 64), (9907, 512, 64), (513, 512, 64), (300, 48, 16)]
)
def test_windows_cover_the_sequence_and_blend_to_one(frames: int, size: int, overlap: int) -> None:
    spans = windows(frames, size, overlap)
    assert spans[0][0] == 0 and spans[-1][1] == frames
    assert all(b - a <= size for a, b in spans)
    shared = [prev[1] - nxt[0] for prev, nxt in itertools.pairwise(spans)]
    assert min(shared) >= overlap
    assert all(nxt[0] >= prev[1] for prev, nxt in zip(spans, spans[2:], strict=False))
    # Linear work: the duplicated frames are (n - 1) overlaps, not a multiple of the length.
    assert sum(b - a for a, b in spans) <= frames + (len(spans) - 1) * (overlap + 1)
    total = np.zeros(frames)
    for (a, b), w in zip(spans, blend_weights(spans), strict=True):
        assert np.all(w > 0)
        total[a:b] += w
    np.testing.assert_allclose(total, 1.0)
    assert windows(size, size, overlap) == [(0, size)]


def test_windows_keep_the_accuracy_of_one_solve(
    realistic: tuple[Observations, HumanMotion],
) -> None:
    obs, whole = realistic
    windowed = Unified(RigHumanModel(), window_frames=24, window_overlap=8).reconstruct(obs)
    assert "windows of 24 frames" in windowed.notes[-1]
    for motion in (whole, windowed):
        assert np.all(np.isfinite(motion.hands))
    mw, _ = reconstruction_metrics(windowed, obs)
    m1, _ = reconstruction_metrics(whole, obs)
    tw, _ = truth_metrics(windowed, obs.truth)
    t1, _ = truth_metrics(whole, obs.truth)
    for key in ("reconstruction.hand_2d_px_mean", "reconstruction.hand_2d_px_p95"):
        assert mw[key] < WINDOW_ACCURACY_RATIO * m1[key]
    assert tw["truth.fingertip_mm_mean"] < WINDOW_ACCURACY_RATIO * t1["truth.fingertip_mm_mean"]
    # Blended seams: no acceleration spike beyond what one solve has anywhere.
    assert (
        mw["reconstruction.accel_mm_max"]
        < WINDOW_ACCURACY_RATIO * m1["reconstruction.accel_mm_max"]
    )


def test_bad_options_and_inputs_are_named() -> None:
    with pytest.raises(ConfigError, match="window_frames"):
        Unified(RigHumanModel(), window_frames=4)
    with pytest.raises(ConfigError, match="window_overlap"):
        Unified(RigHumanModel(), window_frames=60, window_overlap=30)
    with pytest.raises(ConfigError, match="robust"):
        Unified(RigHumanModel(), robust="tukey")
    with pytest.raises(ConfigError, match="human model"):
        Unified("${human}")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"weights\.body"):
        Unified(RigHumanModel(), weights={"body": -1.0})
    with pytest.raises(ConfigError, match="valid"):
        Unified(RigHumanModel(), scales={"hand_mm": 1.0})
    import dataclasses

    obs = dataclasses.replace(_observe("exact"), body_2d=None, hand_2d=None)
    with pytest.raises(InputError, match="image-space"):
        Unified(RigHumanModel()).reconstruct(obs)


def test_hydra_builds_unified_with_the_runs_human_model() -> None:
    from hydra import compose, initialize_config_module
    from hydra.utils import instantiate

    from retarget_framework.plugins import register_configs

    register_configs()
    with initialize_config_module("retarget_conf", version_base="1.3"):
        cfg = compose(
            "config",
            overrides=["+robot=haier_s01", "+solver=pinocchio", "human.dtype=float32"],
        )
    assert cfg.reconstruction._target_.endswith("Unified")
    assert cfg.repair._target_.endswith("RoundTrip")
    reconstructor = instantiate(cfg.reconstruction, _convert_="all")
    repairer = instantiate(cfg.repair, _convert_="all")
    for stage in (reconstructor, repairer):
        assert isinstance(stage.human, RigHumanModel) and stage.human.dtype == torch.float32


def _rotations_about_z(angles: np.ndarray) -> np.ndarray:
    c, s = np.cos(angles), np.sin(angles)
    R = np.zeros((angles.size, 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    return R


def test_smooth_root_removes_jitter_keeps_rotations_and_leaves_missing_frames():
    rng = np.random.default_rng(3)
    T = 80
    course = np.linspace(0.0, 0.6, T)  # a slow turn [rad]
    jitter = np.deg2rad(2.0) * rng.standard_normal(T)
    R = _rotations_about_z(course + jitter)
    t = np.stack([np.linspace(0, 0.2, T), np.zeros(T), 2.5 + 0.01 * rng.standard_normal(T)], 1)
    R[10], t[10] = np.nan, np.nan
    init = {
        "root_rotation": torch.as_tensor(R),
        "root_translation": torch.as_tensor(t),
        "arms": torch.zeros(T, 20),
    }
    out = smooth_root(init, 2.0)
    Rs = out["root_rotation"].numpy()
    assert torch.equal(out["arms"], init["arms"])
    assert np.all(np.isnan(Rs[10])) and np.all(np.isnan(out["root_translation"].numpy()[10]))
    ok = np.arange(T) != 10
    np.testing.assert_allclose(
        Rs[ok] @ np.swapaxes(Rs[ok], 1, 2), np.broadcast_to(np.eye(3), (T - 1, 3, 3)), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(Rs[ok]), 1.0, atol=1e-12)
    angle = np.arctan2(Rs[ok, 1, 0], Rs[ok, 0, 0])
    inner = slice(5, -5)  # away from the edges, where the kernel is one-sided
    err_before = np.abs(course + jitter - course)[ok][inner]
    err_after = np.abs(angle - course[ok])[inner]
    assert err_after.mean() < 0.5 * err_before.mean(), "the jitter about the course must drop"
    assert smooth_root(init, 0.0) is init


def test_smooth_root_keeps_a_constant_root_exactly():
    R = np.broadcast_to(_rotations_about_z(np.array([0.3])), (12, 3, 3)).copy()
    init = {"root_rotation": torch.as_tensor(R), "root_translation": torch.ones(12, 3)}
    out = smooth_root(init, 3.0)
    np.testing.assert_allclose(out["root_rotation"].numpy(), R, atol=1e-12)
    np.testing.assert_allclose(out["root_translation"].numpy(), 1.0, atol=1e-12)


def test_root_smoothing_option_is_validated():
    with pytest.raises(ConfigError, match="root_smoothing_frames must be >= 0"):
        Unified(RigHumanModel(), root_smoothing_frames=-1.0)


def _body_3d_evidence(seed: int, T: int = 5) -> tuple[np.ndarray, Any]:
    """A body (T, 7, 3) and evidence of it: its arm landmarks relative to its neck, moved."""
    from retarget_plugins.reconstruction.unified.evidence import Evidence

    rng = np.random.default_rng(seed)
    body = rng.normal(size=(T, 7, 3)) * 0.2 + [0.0, 0.0, 2.5]
    rel = body[:, 1:] - body[:, :1] + rng.normal(size=(T, 6, 3)) * 0.03
    w = rng.uniform(0.2, 1.0, size=(T, 6))
    w[0, 2] = 0.0
    z = torch.zeros(1)
    ev = Evidence(z, z, z, z, z, z, z, np.zeros((T, 2)), rel, w)
    return body, ev


@pytest.mark.parametrize("robust", ["cauchy", "huber", "l2"])
def test_body_3d_term_gradient_matches_finite_differences(robust: str) -> None:
    from retarget_plugins.reconstruction.unified.evidence import body_3d_term

    body, ev = _body_3d_evidence(0)
    value, grad = body_3d_term(body, ev, 1.7, 0.02, robust)
    assert value > 0
    h = 1e-7
    fd = np.zeros_like(body)
    for idx in itertools.product(*(range(n) for n in body.shape)):
        up, down = body.copy(), body.copy()
        up[idx] += h
        down[idx] -= h
        f_up, f_down = (body_3d_term(b, ev, 1.7, 0.02, robust)[0] for b in (up, down))
        fd[idx] = (f_up - f_down) / (2 * h)
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-4)


def test_body_3d_term_ignores_translation_and_vanishes_on_its_evidence() -> None:
    from retarget_plugins.reconstruction.unified.evidence import body_3d_term

    body, ev = _body_3d_evidence(1)
    value, grad = body_3d_term(body, ev, 1.0, 0.02, "cauchy")
    moved, grad_moved = body_3d_term(body + np.array([0.3, -0.2, 1.0]), ev, 1.0, 0.02, "cauchy")
    assert moved == pytest.approx(value, rel=1e-12)
    np.testing.assert_allclose(grad_moved, grad, atol=1e-9)
    np.testing.assert_allclose(grad.sum(axis=1), 0.0, atol=1e-9)  # translation-free
    exact = ev._replace(body_3d=body[:, 1:] - body[:, :1])
    value_exact, grad_exact = body_3d_term(body, exact, 1.0, 0.02, "cauchy")
    assert value_exact == pytest.approx(0.0, abs=1e-20)
    np.testing.assert_allclose(grad_exact, 0.0, atol=1e-12)
    assert body_3d_term(body, ev, 0.0, 0.02, "cauchy")[0] == 0.0


def test_lifted_or_unsure_3d_is_not_body_3d_evidence() -> None:
    """Evidence weights: zero where the observer marks its 3D as derived (a 2D lift), where
    a point or the neck is not finite, and in invalid frames."""
    from dataclasses import replace

    from retarget_plugins.reconstruction.unified.evidence import evidence

    obs = _observe("realistic")
    ev = evidence(obs, torch.float64)
    assert ev.body_3d.shape == (obs.frames, 6, 3) and np.all(ev.body_3d_w > 0)
    body = obs.init_body_3d.copy()
    body[3, 1] = np.nan  # the neck: every arm landmark of frame 3 loses its reference
    body[4, 6] = np.nan  # the left wrist of frame 4
    valid = obs.valid.copy()
    valid[5] = False
    ev = evidence(replace(obs, init_body_3d=body, valid=valid), torch.float64)
    assert np.all(ev.body_3d_w[3] == 0) and np.all(ev.body_3d_w[5] == 0)
    assert ev.body_3d_w[4, 4] == 0 and np.all(np.delete(ev.body_3d_w[4], 4) > 0)
    assert np.all(np.isfinite(ev.body_3d))
    lifted = replace(obs, init_body_3d_conf=np.zeros(obs.init_body_3d.shape[:2]))
    assert not np.any(evidence(lifted, torch.float64).body_3d_w)
