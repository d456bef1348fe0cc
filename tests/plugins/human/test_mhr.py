"""The ``mhr`` human model, against small TorchScript modules with MHR's signature."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.types import Observations
from retarget_plugins.human import hand_block as hb
from retarget_plugins.human.mhr import (
    DEFAULT_HAND_JOINTS,
    INIT_CAMERA_TRANSLATION,
    INIT_IDENTITY,
    INIT_MODEL_PARAMS,
    MHRHumanModel,
)

EXACT = 1e-5  # [m] float32 model arithmetic


class ToyMHR(torch.nn.Module):
    """MHR's signature with a linear skeleton: joint positions [cm] = params @ W."""

    def __init__(self) -> None:
        super().__init__()
        g = torch.Generator().manual_seed(0)
        self.register_buffer("W", torch.randn(204, 127 * 3, generator=g))
        self.register_buffer("Wi", torch.randn(45, 127 * 3, generator=g))

    def forward(
        self, identity: torch.Tensor, model_parameters: torch.Tensor, face_expr_coeffs: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        B = model_parameters.shape[0]
        pos = (model_parameters @ self.W + identity @ self.Wi).reshape(B, 127, 3)
        quat = torch.zeros(B, 127, 4)
        skel = torch.cat([pos, quat, torch.ones(B, 127, 1)], dim=-1)
        verts = torch.zeros(B, 10, 3) + face_expr_coeffs.sum()
        return verts, skel


class OneInput(torch.nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x


class WrongSkeleton(torch.nn.Module):
    def forward(
        self, identity: torch.Tensor, model_parameters: torch.Tensor, face_expr_coeffs: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        B = model_parameters.shape[0]
        return torch.zeros(B, 10, 3), torch.zeros(B, 24, 8)


def save(module: torch.nn.Module, path: Path) -> str:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.jit.script(module).save(str(path))
    return str(path)


@pytest.fixture
def toy_path(tmp_path: Path) -> str:
    return save(ToyMHR(), tmp_path / "mhr_model.pt")


def expected_joints(params: dict[str, torch.Tensor]) -> torch.Tensor:
    """Camera-frame joints [m] built independently from formats.md's indices."""
    full = params["model_params"].clone()
    full[:, 40:50] = params["arms"][:, 0]
    full[:, 30:40] = params["arms"][:, 1]
    euler = hb.block_to_euler(params["hands"])
    full[:, list(hb.HAND_DOF_MODEL_INDEX_LEFT)] = euler[:, 0]
    full[:, list(hb.HAND_DOF_MODEL_INDEX_RIGHT)] = euler[:, 1]
    toy = ToyMHR()
    pos = (full.float() @ toy.W + params["identity"].float() @ toy.Wi).reshape(-1, 127, 3)
    cam = pos.double() * torch.tensor([1.0, -1.0, -1.0]) / 100.0
    return cam + params["root_translation"][:, None, :]


def random_inputs(rng: np.random.Generator, T: int) -> dict[str, torch.Tensor]:
    return {
        "arms": torch.as_tensor(rng.normal(size=(T, 2, 10))),
        "hands": torch.as_tensor(rng.normal(size=(T, 2, 54))),
        "model_params": torch.as_tensor(rng.normal(size=(T, 204))),
        "identity": torch.as_tensor(rng.normal(size=(T, 45))),
        "root_translation": torch.as_tensor(rng.normal(size=(T, 3))),
    }


def test_landmarks_read_the_skeleton_in_camera_metres(toy_path: str, rng) -> None:
    model = MHRHumanModel(toy_path)
    params = random_inputs(rng, 5)
    lm = model.forward(params)
    joints = expected_joints(params)
    torch.testing.assert_close(
        lm.body, joints[:, [110, 75, 39, 76, 40, 78, 42]], atol=EXACT, rtol=0
    )
    torch.testing.assert_close(
        lm.hands[:, 0], joints[:, DEFAULT_HAND_JOINTS[0]], atol=EXACT, rtol=0
    )
    torch.testing.assert_close(
        lm.hands[:, 1], joints[:, DEFAULT_HAND_JOINTS[1]], atol=EXACT, rtol=0
    )
    # OpenPose order: wrist, then thumb1..tip of the skeleton (formats.md §1.5-1.6).
    assert DEFAULT_HAND_JOINTS[1][:5] == [42, 61, 62, 63, 64]
    assert DEFAULT_HAND_JOINTS[0][17:] == [80, 81, 82, 83]


def test_gradients_reach_the_arm_and_hand_blocks(toy_path: str, rng) -> None:
    model = MHRHumanModel(toy_path)  # float32 like the real asset; gradients in float64
    params = random_inputs(rng, 3)
    arms = params["arms"].clone().requires_grad_(True)
    hands = params["hands"].clone().requires_grad_(True)
    lm = model.forward({**params, "arms": arms, "hands": hands})
    g_arms, g_hands = torch.autograd.grad(lm.hands[1].sum(), (arms, hands))
    assert g_arms[1].abs().sum() > 0 and g_hands[1].abs().sum() > 0
    assert torch.all(g_arms[[0, 2]] == 0) and torch.all(g_hands[[0, 2]] == 0)


def test_missing_file_names_the_option(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere" / "mhr_model.pt"
    with pytest.raises(ConfigError, match=r"human\.model_path=.*nowhere"):
        MHRHumanModel(str(missing))


def test_no_path_fails_on_use_not_on_construction() -> None:
    model = MHRHumanModel()  # the registered default instantiates (retarget-plugins lists it)
    assert "model_path=None" in repr(model)
    with pytest.raises(ConfigError, match=r"human\.model_path"):
        _ = model.module


def test_foreign_file_is_rejected(tmp_path: Path) -> None:
    bad = tmp_path / "mhr_model.pt"
    bad.write_text("not an archive")
    with pytest.raises(InputError, match="not a TorchScript archive"):
        MHRHumanModel(str(bad))


def test_wrong_signature_and_outputs_are_rejected(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="three tensors"):
        MHRHumanModel(save(OneInput(), tmp_path / "one.pt"))
    with pytest.raises(InputError, match=r"skel_state \(B, 127, 8\)"):
        MHRHumanModel(save(WrongSkeleton(), tmp_path / "wrong.pt"))


def test_initialise_reproduces_the_frame_wise_parameters(toy_path: str, rng) -> None:
    T = 6
    mp = rng.normal(size=(T, 204))
    # Hands as SAM 3D Body leaves them: Euler DoFs in the canonical decode range.
    mp[:, 68:122] = rng.uniform(-1.0, 1.0, size=(T, 54))
    shape = rng.normal(size=(T, 45))
    cam_t = rng.normal(size=(T, 3))
    valid = np.ones(T, dtype=bool)
    valid[2] = False
    obs = Observations(
        sequence="toy",
        fps=30.0,
        image_size=(64, 48),
        intrinsics=np.eye(3),
        valid=valid,
        init_params={INIT_MODEL_PARAMS: mp, INIT_IDENTITY: shape, INIT_CAMERA_TRANSLATION: cam_t},
    )
    model = MHRHumanModel(toy_path)
    params = model.initialise(obs)
    assert params["arms"].shape == (T, 2, 10) and params["hands"].shape == (T, 2, 54)
    torch.testing.assert_close(model.model_parameters(params)[valid], torch.as_tensor(mp)[valid])
    np.testing.assert_allclose(params["identity"][0].numpy(), np.median(shape[valid], axis=0))
    lm = model.forward(params)
    ref = {**params, "model_params": torch.as_tensor(mp)}
    torch.testing.assert_close(lm.body[valid], model.forward(ref).body[valid], atol=EXACT, rtol=0)
    with pytest.raises(InputError, match="mhr_model_params"):
        model.initialise(
            Observations(
                sequence="x", fps=30.0, image_size=(4, 4), intrinsics=np.eye(3), valid=valid
            )
        )
