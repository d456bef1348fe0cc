"""The rig's fit to 3D landmarks: round trips of random poses, noise, chunking, missing
hands and invalid frames."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from rig_cases import FIT_BODY_MM, FIT_HAND_MM, observed, random_params

from retarget_framework.errors import ConfigError, InputError
from retarget_plugins.human import hand_block as hb
from retarget_plugins.human.rig.model import RigHumanModel


@pytest.fixture
def model() -> RigHumanModel:
    return RigHumanModel()


def test_fit_reproduces_landmarks_of_random_poses(model: RigHumanModel, rng) -> None:
    T = 120
    body, hands = observed(random_params(rng, T), model)
    fit = model.fit_to_landmarks(body, hands, np.ones(T, dtype=bool))
    assert fit["arms"].shape == (T, 2, 10) and fit["hands"].shape == (T, 2, 54)
    lm = model.forward(fit)
    e_body = 1e3 * np.linalg.norm(lm.body.numpy() - body[:, 1:8], axis=-1)  # [mm]
    e_hand = 1e3 * np.linalg.norm(lm.hands.numpy() - hands, axis=-1)
    assert e_body.mean() < FIT_BODY_MM and e_hand.mean() < FIT_HAND_MM
    assert np.percentile(e_hand, 95) < FIT_HAND_MM


def test_fit_with_noise_stays_at_the_noise_level(model: RigHumanModel, rng) -> None:
    T, sigma = 40, 0.003  # [m] per axis
    body, hands = observed(random_params(rng, T), model)
    noisy_b = body + sigma * rng.normal(size=body.shape)
    noisy_h = hands + sigma * rng.normal(size=hands.shape)
    lm = model.forward(model.fit_to_landmarks(noisy_b, noisy_h, np.ones(T, dtype=bool)))
    # A 3-D Gaussian of σ per axis has mean norm ≈ 1.6σ: the fit's residual must stay
    # below it, and so must its error against the clean landmarks (it filters, not adds).
    for clean, noisy, fitted in (
        (body[:, 1:8], noisy_b[:, 1:8], lm.body),
        (hands, noisy_h, lm.hands),
    ):
        assert np.linalg.norm(fitted.numpy() - noisy, axis=-1).mean() < 1.6 * sigma
        assert np.linalg.norm(fitted.numpy() - clean, axis=-1).mean() < 1.6 * sigma


def test_fit_of_a_frame_depends_on_its_chunk_only(rng) -> None:
    """The polish solves chunks of ``fit_chunk_frames`` frames: a frame's fit is the same
    in a longer sequence (one LBFGS over every frame would couple them all)."""
    T, sigma = 24, 0.003  # [m] noise: every frame needs the polish
    body, hands = observed(random_params(rng, T), RigHumanModel())
    body += sigma * rng.normal(size=body.shape)
    hands += sigma * rng.normal(size=hands.shape)
    half, ok = T // 2, np.ones(T, dtype=bool)
    alone = RigHumanModel(fit_chunk_frames=half).fit_to_landmarks(
        body[:half], hands[:half], ok[:half]
    )
    chunked = RigHumanModel(fit_chunk_frames=half).fit_to_landmarks(body, hands, ok)
    joint = RigHumanModel(fit_chunk_frames=T).fit_to_landmarks(body, hands, ok)
    for key in ("arms", "hands"):
        # (batched closed-form arithmetic rounds differently by batch size)
        torch.testing.assert_close(chunked[key][:half], alone[key], rtol=0, atol=1e-9)
        assert not torch.allclose(joint[key][:half], alone[key], rtol=0, atol=1e-6)
    for bad in (0, 2.5, True, "64"):
        with pytest.raises(ConfigError, match="fit_chunk_frames must be an integer >= 1"):
            RigHumanModel(fit_chunk_frames=bad)  # type: ignore[arg-type]


def test_fit_without_hands_and_with_invalid_frames(model: RigHumanModel, rng) -> None:
    T = 10
    body, _ = observed(random_params(rng, T), model)
    valid = np.ones(T, dtype=bool)
    valid[3] = False
    body[5] = np.nan
    fit = model.fit_to_landmarks(body, None, valid)
    lm = model.forward(fit)
    good = [t for t in range(T) if t not in (3, 5)]
    err = np.linalg.norm(lm.body.numpy()[good] - body[good, 1:8], axis=-1)
    assert err.mean() < 1e-3 * FIT_BODY_MM
    torch.testing.assert_close(hb.decode(fit["hands"]), torch.zeros(T, 2, 27, dtype=torch.float64))
    torch.testing.assert_close(fit["root_translation"][5], fit["root_translation"][4])
    with pytest.raises(InputError, match="no valid frame"):
        model.fit_to_landmarks(body, None, np.zeros(T, dtype=bool))
