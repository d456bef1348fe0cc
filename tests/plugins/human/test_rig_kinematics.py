"""The rig's compiled landmark kernel equals its torch chain, and its backward is the
Jacobian.

The reference is the rig's own torch implementation (:mod:`~retarget_plugins.human.rig.chain`:
``arm_chain``, ``hand_points``) differentiated by autograd; the closed-form backward is
also checked against central differences (``gradcheck``).
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
import torch
from rig_cases import GRAD_TOL, ROUNDING, random_params

from retarget_framework.stages.human_model import HumanLandmarks
from retarget_plugins.human.rig.chain import rest_frames
from retarget_plugins.human.rig.kinematics import (
    DOF_DESCENDANTS,
    DOF_OFFSETS,
    DOF_PIVOT,
    N_DOFS,
    RigKinematics,
    RigLandmarksFunction,
)
from retarget_plugins.human.rig.model import RigHumanModel
from retarget_plugins.human.rig.shape import SIDE_MIRROR


def reference_landmarks(
    model: RigHumanModel, q: torch.Tensor, d: torch.Tensor, R: torch.Tensor, t: torch.Tensor
) -> HumanLandmarks:
    """The landmarks written with the torch chain (what the kernel must reproduce)."""
    side = torch.as_tensor(SIDE_MIRROR, dtype=q.dtype)
    chain = model.arm_chain(q)
    hands = chain.wrist[..., None, :] + model.hand_points(d) @ chain.hand.transpose(-1, -2)
    joints = torch.stack([chain.shoulder, chain.elbow, chain.wrist], dim=2) * side[:, None]
    Rt = R.transpose(-1, -2)[:, None]
    joints_cam = joints @ Rt + t[:, None, None]
    hands_cam = (hands * side[:, None]) @ Rt + t[:, None, None]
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
    kernel = RigKinematics(model.shape, rest_frames(model.shape))
    assert torch.autograd.gradcheck(lambda *a: RigLandmarksFunction.apply(kernel, *a), xs)


def test_every_dof_moves_exactly_its_descendants() -> None:
    # The tree the backward sums over: arms first (10), then the 27 hand DoFs.
    assert DOF_PIVOT.shape == (N_DOFS,) and DOF_OFFSETS[-1] == DOF_DESCENDANTS.size
    desc = [set(DOF_DESCENDANTS[a:b]) for a, b in itertools.pairwise(DOF_OFFSETS)]
    assert desc[0] == set(range(24))  # the clavicle moves everything
    assert all(desc[j] == set(range(3, 24)) for j in (7, 8, 9))  # the wrist: the hand
    assert all(len(desc[10 + j]) in (1, 2, 3, 4) for j in range(27))
