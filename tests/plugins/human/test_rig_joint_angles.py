"""The rig's compiled input map equals the soft limits and the hand decoding in torch, and
its backward is their autograd gradient (and central differences, ``gradcheck``)."""

from __future__ import annotations

import torch
from rig_cases import GRAD_TOL, ROUNDING

from retarget_plugins.human import hand_block as hb
from retarget_plugins.human.rig.joint_angles import JointAnglesFunction
from retarget_plugins.human.rig.model import RigHumanModel, joint_angle_map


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
    q, d = JointAnglesFunction.apply(joint_angle_map(), a2, h2)
    ((q * g_q).sum() + (d * g_d).sum()).backward()
    for ref, got in ((a.grad, a2.grad), (h.grad, h2.grad)):
        torch.testing.assert_close(got, ref, atol=GRAD_TOL * float(ref.abs().max()), rtol=0)
    xs = (arms[:2].clone().requires_grad_(True), hands[:2].clone().requires_grad_(True))
    assert torch.autograd.gradcheck(
        lambda x, y: JointAnglesFunction.apply(joint_angle_map(), x, y), xs
    )
