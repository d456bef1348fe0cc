"""The rig's compiled kernels equal its torch chain, and their backward is the Jacobian.

The reference is the rig's own torch implementation (``arm_chain``, ``hand_points``,
``limited_arms``, ``hand_block.decode``) differentiated by autograd; the closed-form
backward is also checked against central differences (``gradcheck``).
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
import torch
from test_rig import random_params

from retarget_framework.errors import InputError
from retarget_framework.stages.human_model import HumanLandmarks, HumanModel
from retarget_plugins.human import hand_block as hb
from retarget_plugins.human.rig import RigHumanModel, _joint_angle_map
from retarget_plugins.human.rig_kinematics import (
    DOF_DESCENDANTS,
    DOF_OFFSETS,
    DOF_PIVOT,
    N_DOFS,
    JointAnglesFunction,
    RigLandmarksFunction,
)

ROUNDING = 1e-12  # [m] or [rad]: the same arithmetic in another order
GRAD_TOL = 1e-10  # relative to the gradient's largest entry


def reference_landmarks(
    model: RigHumanModel, q: torch.Tensor, d: torch.Tensor, R: torch.Tensor, t: torch.Tensor
) -> HumanLandmarks:
    """The landmarks written with the torch chain (what the kernel must reproduce)."""
    c = model._const(q.dtype)
    chain = model.arm_chain(q)
    hands = chain.wrist[..., None, :] + model.hand_points(d) @ chain.hand.transpose(-1, -2)
    joints = torch.stack([chain.shoulder, chain.elbow, chain.wrist], dim=2) * c.side[:, None]
    Rt = R.transpose(-1, -2)[:, None]
    joints_cam = joints @ Rt + t[:, None, None]
    hands_cam = (hands * c.side[:, None]) @ Rt + t[:, None, None]
    body = torch.cat([t[:, None], joints_cam.transpose(1, 2).reshape(-1, 6, 3)], dim=1)
    return HumanLandmarks(body=body, hands=hands_cam)


@pytest.fixture
def model() -> RigHumanModel:
    m = RigHumanModel()
    m.shape = dataclasses.replace(m.shape, scale=1.07)  # lengths scaled too
    return m


def _inputs(rng: np.random.Generator, T: int) -> list[torch.Tensor]:
    p = random_params(rng, T)
    q = torch.as_tensor(rng.uniform(-1.5, 1.5, size=(T, 2, 10)))  # beyond the limits too
    d = torch.as_tensor(rng.uniform(-1.0, 1.0, size=(T, 2, 27)))
    return [q, d, p["root_rotation"], p["root_translation"]]


def test_landmarks_equal_the_torch_chain(model: RigHumanModel, rng) -> None:
    q, d, R, t = _inputs(rng, 40)
    ref = reference_landmarks(model, q, d, R, t)
    got = model.landmarks_from_angles(q, d, R, t)
    torch.testing.assert_close(got.body, ref.body, atol=ROUNDING, rtol=0)
    torch.testing.assert_close(got.hands, ref.hands, atol=ROUNDING, rtol=0)


def test_backward_equals_autograd_of_the_torch_chain(model: RigHumanModel, rng) -> None:
    inputs = _inputs(rng, 12)
    g_body = torch.as_tensor(rng.normal(size=(12, 7, 3)))
    g_hands = torch.as_tensor(rng.normal(size=(12, 2, 21, 3)))
    grads = []
    for fn in (reference_landmarks, RigHumanModel.landmarks_from_angles):
        xs = [x.clone().requires_grad_(True) for x in inputs]
        lm = fn(model, *xs)
        ((lm.body * g_body).sum() + (lm.hands * g_hands).sum()).backward()
        grads.append([x.grad for x in xs])
    for name, ref, got in zip(("arms", "hand dofs", "root R", "root t"), *grads, strict=True):
        scale = float(ref.abs().max())
        assert scale > 0, name
        torch.testing.assert_close(got, ref, atol=GRAD_TOL * scale, rtol=0, msg=name)


def test_backward_matches_central_differences(model: RigHumanModel, rng) -> None:
    xs = [x.clone().requires_grad_(True) for x in _inputs(rng, 2)]
    kernel = model._kinematics()
    assert torch.autograd.gradcheck(lambda *a: RigLandmarksFunction.apply(kernel, *a), xs)


def test_float32_model_stays_float32(rng) -> None:
    model = RigHumanModel(dtype="float32")
    p = {k: v.to(torch.float32) for k, v in random_params(rng, 5).items()}
    lm = model.forward(p)
    ref = RigHumanModel().forward({k: v.to(torch.float64) for k, v in p.items()})
    assert lm.body.dtype == lm.hands.dtype == torch.float32
    torch.testing.assert_close(lm.hands.double(), ref.hands, atol=1e-5, rtol=0)


def test_every_dof_moves_exactly_its_descendants() -> None:
    # The tree the backward sums over: arms first (10), then the 27 hand DoFs.
    assert DOF_PIVOT.shape == (N_DOFS,) and DOF_OFFSETS[-1] == DOF_DESCENDANTS.size
    desc = [set(DOF_DESCENDANTS[a:b]) for a, b in itertools.pairwise(DOF_OFFSETS)]
    assert desc[0] == set(range(24))  # the clavicle moves everything
    assert all(desc[j] == set(range(3, 24)) for j in (7, 8, 9))  # the wrist: the hand
    assert all(len(desc[10 + j]) in (1, 2, 3, 4) for j in range(27))


def test_joint_angles_equal_soft_limits_and_decode(rng) -> None:
    arms = torch.as_tensor(1.5 * rng.normal(size=(30, 2, 10)))  # far into the saturation
    hands = torch.as_tensor(rng.normal(size=(30, 2, 54)))
    q, d = RigHumanModel().joint_angles({"arms": arms, "hands": hands}).values()
    torch.testing.assert_close(q, RigHumanModel().limited_arms(arms), atol=ROUNDING, rtol=0)
    torch.testing.assert_close(d, hb.decode(hands), atol=ROUNDING, rtol=0)


def test_joint_angles_backward(rng) -> None:
    arms = torch.as_tensor(1.5 * rng.normal(size=(8, 2, 10)))
    hands = torch.as_tensor(rng.normal(size=(8, 2, 54)))
    g_q = torch.as_tensor(rng.normal(size=(8, 2, 10)))
    g_d = torch.as_tensor(rng.normal(size=(8, 2, 27)))
    a, h = arms.clone().requires_grad_(True), hands.clone().requires_grad_(True)
    ((RigHumanModel().limited_arms(a) * g_q).sum() + (hb.decode(h) * g_d).sum()).backward()
    a2, h2 = arms.clone().requires_grad_(True), hands.clone().requires_grad_(True)
    q, d = JointAnglesFunction.apply(_joint_angle_map(), a2, h2)
    ((q * g_q).sum() + (d * g_d).sum()).backward()
    for ref, got in ((a.grad, a2.grad), (h.grad, h2.grad)):
        torch.testing.assert_close(got, ref, atol=GRAD_TOL * float(ref.abs().max()), rtol=0)
    xs = (arms[:2].clone().requires_grad_(True), hands[:2].clone().requires_grad_(True))
    assert torch.autograd.gradcheck(
        lambda x, y: JointAnglesFunction.apply(_joint_angle_map(), x, y), xs
    )


@pytest.mark.parametrize("wrt", [("arms",), ("arms", "hands")])
def test_forward_vjp_equals_autograd_through_forward(model: RigHumanModel, rng, wrt) -> None:
    """The rig's compiled forward_vjp against the base class's (torch autograd through
    the model's forward): same landmarks, same input gradients for random cotangents."""
    params = {k: v.numpy() for k, v in random_params(rng, 9).items()}
    body, hands, vjp = model.forward_vjp(params, wrt)
    want_body, want_hands, want_vjp = HumanModel.forward_vjp(model, params, wrt)
    np.testing.assert_allclose(body, want_body, atol=ROUNDING)
    np.testing.assert_allclose(hands, want_hands, atol=ROUNDING)
    g_body, g_hands = rng.normal(size=body.shape), rng.normal(size=hands.shape)
    got, want = vjp(g_body, g_hands), want_vjp(g_body, g_hands)
    assert set(got) == set(wrt) == set(want)
    for name in wrt:
        assert got[name].shape == params[name].shape
        scale = np.abs(want[name]).max()
        np.testing.assert_allclose(got[name], want[name], atol=GRAD_TOL * scale, err_msg=name)


def test_forward_vjp_rejects_inputs_it_does_not_differentiate(model: RigHumanModel, rng) -> None:
    params = {k: v.numpy() for k, v in random_params(rng, 2).items()}
    with pytest.raises(InputError, match="root_rotation"):
        model.forward_vjp(params, ("arms", "root_rotation"))
