"""The ``rig`` human model: registration, geometry, Jacobian, limits, batching, the
initialisation, the shape as state, dtypes and the compiled forward_vjp."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from rig_cases import FIT_BODY_MM, FIT_HAND_MM, GRAD_TOL, ROUNDING, random_params

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.plugins import options
from retarget_framework.stages.human_model import HumanModel
from retarget_framework.types import HAND_INDEX, HAND_LITTLE, HAND_MIDDLE, HAND_THUMB
from retarget_plugins.human import hand_block as hb
from retarget_plugins.human.rig.chain import (
    ARM_LIMITS,
    ARM_PARAMETER_NAMES,
    HAND_PARAMETER_NAMES,
    R_FACING_CAMERA,
)
from retarget_plugins.human.rig.model import RigHumanModel
from retarget_plugins.human.rig.shape import RigShape
from retarget_plugins.observers.demo import DemoObserver

EXACT = 1e-12  # [m] same arithmetic, rounding only
FD_STEP = 1e-6  # central-difference step [rad]
FD_TOL = 1e-5  # Jacobian agreement


@pytest.fixture
def model() -> RigHumanModel:
    return RigHumanModel()


@pytest.fixture
def scaled_model() -> RigHumanModel:
    m = RigHumanModel()
    m.shape = dataclasses.replace(m.shape, scale=1.07)  # lengths scaled too
    return m


def test_registered_and_named() -> None:
    assert {"rig", "mhr"} <= set(options("human"))
    assert len(ARM_PARAMETER_NAMES) == 20 and ARM_PARAMETER_NAMES[0] == "l_clavicle_rx"
    assert ARM_PARAMETER_NAMES[10:] == tuple(
        n.replace("l_", "r_", 1) for n in ARM_PARAMETER_NAMES[:10]
    )
    assert ARM_PARAMETER_NAMES[19] == "r_wrist_rz" and HAND_PARAMETER_NAMES[27] == "r_pinky1_rx"
    with pytest.raises(ConfigError, match="float16"):
        RigHumanModel(dtype="float16")


def test_neutral_pose_hangs_the_arms_palms_in(model: RigHumanModel) -> None:
    zero = {
        "arms": torch.zeros(1, 2, 10, dtype=torch.float64),
        "hands": hb.encode(torch.zeros(1, 2, 27, dtype=torch.float64)),
        "root_rotation": torch.as_tensor(R_FACING_CAMERA)[None],
        "root_translation": torch.zeros(1, 3, dtype=torch.float64),
    }
    lm = model.forward(zero)
    body, hands = lm.body[0].numpy(), lm.hands[0].numpy()
    s = model.shape
    assert body[1, 0] > 0 > body[2, 0]  # the left shoulder is on the image's right (+x)
    for side in (0, 1):
        shoulder, elbow, wrist = body[1 + side], body[3 + side], body[5 + side]
        np.testing.assert_allclose(elbow - shoulder, [0, s.upper_arm[side], 0], atol=EXACT)
        np.testing.assert_allclose(wrist - elbow, [0, s.forearm[side], 0], atol=EXACT)
        h = hands[side]
        np.testing.assert_allclose(h[0], wrist, atol=EXACT)
        assert h[HAND_MIDDLE[3], 1] > h[HAND_MIDDLE[0], 1] > wrist[1]  # fingers point down
        # Palm toward the thigh: thumb and index forward (toward the camera, -z).
        assert h[HAND_THUMB[3], 2] < h[HAND_LITTLE[0], 2]
        assert h[HAND_INDEX[0], 2] < h[HAND_LITTLE[0], 2]
    # The sides mirror each other through the sagittal plane (x -> -x here).
    np.testing.assert_allclose(hands[1] * [-1, 1, 1], hands[0], atol=EXACT)


def test_segment_lengths_hold_in_every_pose(model: RigHumanModel, rng) -> None:
    lm = model.forward(random_params(rng, 50))
    s = model.shape
    for side in (0, 1):
        up = torch.linalg.vector_norm(lm.body[:, 3 + side] - lm.body[:, 1 + side], dim=-1)
        fore = torch.linalg.vector_norm(lm.body[:, 5 + side] - lm.body[:, 3 + side], dim=-1)
        assert torch.allclose(up, torch.tensor(s.upper_arm[side], dtype=up.dtype), atol=EXACT)
        assert torch.allclose(fore, torch.tensor(s.forearm[side], dtype=up.dtype), atol=EXACT)
        tip = torch.linalg.vector_norm(lm.hands[:, side, 8] - lm.hands[:, side, 7], dim=-1)
        assert torch.allclose(tip, torch.tensor(s.finger_phalanges[side, 0, 2]), atol=EXACT)


def test_landmark_jacobian_matches_central_differences(model: RigHumanModel, rng) -> None:
    p = random_params(rng, 2)

    def landmarks(arms: torch.Tensor, hands: torch.Tensor) -> torch.Tensor:
        lm = model.forward({**p, "arms": arms, "hands": hands})
        return torch.cat([lm.body.flatten(), lm.hands.flatten()])

    arms = p["arms"].clone().requires_grad_(True)
    hands = p["hands"].clone().requires_grad_(True)
    assert torch.autograd.gradcheck(landmarks, (arms, hands), eps=FD_STEP, atol=FD_TOL)


def test_limits_respected_for_any_parameters(model: RigHumanModel, rng) -> None:
    params = {
        "arms": torch.as_tensor(5.0 * rng.normal(size=(500, 2, 10))),
        "hands": torch.as_tensor(5.0 * rng.normal(size=(500, 2, 54))),
    }
    angles = model.joint_angles(params)
    lo, hi = torch.as_tensor(ARM_LIMITS[:, 0]), torch.as_tensor(ARM_LIMITS[:, 1])
    assert torch.all(angles["arms"] >= lo) and torch.all(angles["arms"] <= hi)
    dlo, dhi = (torch.as_tensor(hb.HAND_DOF_LIMITS[:, i]) for i in (0, 1))
    assert torch.all(angles["hand_dofs"] >= dlo) and torch.all(angles["hand_dofs"] <= dhi)
    # In-limit arm parameters are the joint angles themselves.
    inner = random_params(rng, 20)["arms"]
    lim = model.limited_arms(inner)
    inside = (inner > lo + 0.1) & (inner < hi - 0.1)
    torch.testing.assert_close(lim[inside], inner[inside], atol=EXACT, rtol=0)


def test_frames_are_independent(model: RigHumanModel, rng) -> None:
    p = random_params(rng, 4)
    arms = p["arms"].clone().requires_grad_(True)
    hands = p["hands"].clone().requires_grad_(True)
    lm = model.forward({**p, "arms": arms, "hands": hands})
    g_arms, g_hands = torch.autograd.grad(lm.body[1].sum() + lm.hands[1].sum(), (arms, hands))
    others = [0, 2, 3]
    assert torch.all(g_arms[others] == 0) and torch.all(g_hands[others] == 0)
    assert g_arms[1].abs().sum() > 0 and g_hands[1].abs().sum() > 0
    alone = model.forward({k: v[1:2] for k, v in p.items()})
    torch.testing.assert_close(alone.hands[0], lm.hands[1].detach(), atol=EXACT, rtol=0)


def test_initialise_reproduces_the_demo_sequence() -> None:
    obs = DemoObserver().observe("grasp_right_mid")
    model = RigHumanModel()
    params = model.initialise(obs)
    lm = model.forward(params)
    e_body = np.linalg.norm(lm.body.numpy() - obs.init_body_3d[:, 1:8], axis=-1)
    e_hand = np.linalg.norm(lm.hands.numpy() - obs.init_hand_3d, axis=-1)
    assert e_body.mean() < 1e-3 * FIT_BODY_MM and e_hand.mean() < 1e-3 * FIT_HAND_MM
    np.testing.assert_allclose(model.shape.upper_arm, 0.30, atol=1e-9)  # the demo's arm


def test_the_fitted_shape_travels_as_state_to_another_instance(rng) -> None:
    """state()/with_state(): a fresh rig given a fitted rig's state forms the same
    landmarks from the same params; the fitted instance is not changed."""
    d = RigShape.default()
    fitted = RigHumanModel(shape=dataclasses.replace(d, upper_arm=np.array([0.33, 0.27])))
    p = random_params(rng, 4)
    fresh = RigHumanModel()
    rebuilt = fresh.with_state(fitted.state())
    assert rebuilt is not fresh and fresh.shape is not rebuilt.shape
    np.testing.assert_array_equal(rebuilt.forward(p).hands, fitted.forward(p).hands)
    assert not np.allclose(fresh.forward(p).hands, fitted.forward(p).hands)
    assert fresh.with_state({}) is fresh
    with pytest.raises(InputError, match="rig shape has the fields"):
        fresh.with_state({"upper_arm": np.ones(2)})


def test_a_model_without_state_refuses_one() -> None:
    class Stateless(HumanModel):
        def parameter_sizes(self) -> dict[str, int]:
            return {}

        def forward(self, params):  # type: ignore[no-untyped-def]
            raise AssertionError

        def initialise(self, observations):  # type: ignore[no-untyped-def]
            raise AssertionError

    model = Stateless()
    assert model.state() == {} and model.with_state({}) is model
    with pytest.raises(InputError, match=r"constants \['scale'\].*same human model"):
        model.with_state({"scale": np.ones(())})


def test_float32_forward(rng) -> None:
    p = random_params(rng, 3)
    lm64 = RigHumanModel().forward(p)
    lm32 = RigHumanModel(dtype="float32").forward({k: v.float() for k, v in p.items()})
    assert lm32.hands.dtype == torch.float32
    torch.testing.assert_close(lm32.hands.double(), lm64.hands, atol=1e-5, rtol=0)


def test_float32_model_stays_float32(rng) -> None:
    model = RigHumanModel(dtype="float32")
    p = {k: v.to(torch.float32) for k, v in random_params(rng, 5).items()}
    lm = model.forward(p)
    ref = RigHumanModel().forward({k: v.to(torch.float64) for k, v in p.items()})
    assert lm.body.dtype == lm.hands.dtype == torch.float32
    torch.testing.assert_close(lm.hands.double(), ref.hands, atol=1e-5, rtol=0)


@pytest.mark.parametrize("wrt", [("arms",), ("arms", "hands")])
def test_forward_vjp_equals_autograd_through_forward(scaled_model: RigHumanModel, rng, wrt) -> None:
    """The rig's compiled forward_vjp against the base class's (torch autograd through
    the model's forward): same landmarks, same input gradients for random cotangents."""
    params = {k: v.numpy() for k, v in random_params(rng, 9).items()}
    body, hands, vjp = scaled_model.forward_vjp(params, wrt)
    want_body, want_hands, want_vjp = HumanModel.forward_vjp(scaled_model, params, wrt)
    np.testing.assert_allclose(body, want_body, atol=ROUNDING)
    np.testing.assert_allclose(hands, want_hands, atol=ROUNDING)
    g_body, g_hands = rng.normal(size=body.shape), rng.normal(size=hands.shape)
    got, want = vjp(g_body, g_hands), want_vjp(g_body, g_hands)
    assert set(got) == set(wrt) == set(want)
    for name in wrt:
        assert got[name].shape == params[name].shape
        scale = np.abs(want[name]).max()
        np.testing.assert_allclose(got[name], want[name], atol=GRAD_TOL * scale, err_msg=name)


def test_forward_vjp_rejects_inputs_it_does_not_differentiate(
    scaled_model: RigHumanModel, rng
) -> None:
    params = {k: v.numpy() for k, v in random_params(rng, 2).items()}
    with pytest.raises(InputError, match="root_rotation"):
        scaled_model.forward_vjp(params, ("arms", "root_rotation"))
