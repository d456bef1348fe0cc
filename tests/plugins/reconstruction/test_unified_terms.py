"""The compiled landmark terms of ``unified`` equal eq. 4's terms written as torch
operations (around the one robust loss, :mod:`.robust`), value and gradient, for every
robust loss and both stages."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch
from torch_camera import project

from retarget_plugins.reconstruction.robust import ROBUST_CODES, rho_array
from retarget_plugins.reconstruction.unified.evidence import (
    ARM_ROWS,
    normalise_local,
    second_difference,
)
from retarget_plugins.reconstruction.unified_terms import (
    LandmarkTerms,
    TermEvidence,
    TermSettings,
)

T = 9
GRAD_TOL = 1e-10  # relative to the gradient's largest entry


def _settings(robust: str, hand_stage: bool) -> TermSettings:
    return TermSettings(
        w_body=1.0, w_hand_2d=0.7, w_hand_3d=1.3, w_temporal=0.9,
        body_px=6.0, hand_px=3.0, local_3d=0.1,
        accel_arm_m=0.01, accel_hand_m=0.015, accel_cam_m=0.003,
        robust=ROBUST_CODES[robust], hand_points=21 if hand_stage else 1,
        local_term=hand_stage, hand_temporal=hand_stage,
    )  # fmt: skip


class Rho(torch.autograd.Function):
    """``apply(s, code)``: the robust loss of :mod:`.robust` as a torch operation, its
    closed-form slope as the gradient (the loss itself is tested in ``test_robust.py``)."""

    @staticmethod
    def forward(ctx: Any, s: torch.Tensor, code: int) -> torch.Tensor:
        value, slope = rho_array(s.detach().numpy(), code)
        ctx.save_for_backward(torch.from_numpy(slope))
        return torch.from_numpy(value)

    @staticmethod
    def backward(ctx: Any, g_value: torch.Tensor) -> tuple[Any, ...]:
        (slope,) = ctx.saved_tensors
        return g_value * slope, None


def reference(
    body: torch.Tensor, hands: torch.Tensor, cam: torch.Tensor, ev: TermEvidence,
    s: TermSettings,
) -> torch.Tensor:  # fmt: skip
    """The terms as unified's objective wrote them before they were compiled."""

    def rho(r: torch.Tensor) -> torch.Tensor:
        return Rho.apply(r, s.robust)

    e = {k: torch.as_tensor(v) for k, v in ev._asdict().items()}
    body_c = body + cam[:, None]
    hand_c = hands + cam[:, None, None]
    r = ((project(body_c, e["K"]) - e["body_2d"]) ** 2).sum(-1) / s.body_px**2
    total = s.w_body * (e["body_w"] * rho(r)).sum()
    n = s.hand_points
    r = ((project(hand_c[:, :, :n], e["K"]) - e["hand_2d"][:, :, :n]) ** 2).sum(-1)
    total = total + s.w_hand_2d * (e["hand_w"][:, :, :n] * rho(r / s.hand_px**2)).sum()
    if s.local_term:
        r = ((normalise_local(hands) - e["local"]) ** 2).sum(-1) / s.local_3d**2
        total = total + s.w_hand_3d * (e["local_w"][..., None] * rho(r)).sum()
    temporal = (second_difference(body_c[:, ARM_ROWS]) ** 2).sum() / s.accel_arm_m**2
    temporal = temporal + (second_difference(cam) ** 2).sum() / s.accel_cam_m**2
    if s.hand_temporal:
        temporal = temporal + (second_difference(hand_c) ** 2).sum() / s.accel_hand_m**2
    return total + s.w_temporal * temporal


@pytest.fixture
def case(rng) -> tuple[list[torch.Tensor], TermEvidence]:
    body = torch.as_tensor(rng.normal(scale=0.3, size=(T, 7, 3)) + np.array([0.0, 0.0, 2.0]))
    hands = torch.as_tensor(rng.normal(scale=0.05, size=(T, 2, 21, 3))) + body[:, 5:7, None]
    body[3, 2, 2] = -0.5  # behind the camera: the depth is clamped
    cam = torch.as_tensor(rng.normal(scale=0.02, size=(T, 3)))
    K = np.array([[900.0, 0, 640], [0, 910.0, 360], [0, 0, 1]])
    weights = rng.uniform(size=(T, 7)) * (rng.uniform(size=(T, 7)) > 0.2)  # some absent
    ev = TermEvidence(
        K=K,
        body_2d=rng.uniform(0, 1000, size=(T, 7, 2)),
        body_w=weights,
        hand_2d=rng.uniform(0, 1000, size=(T, 2, 21, 2)),
        hand_w=rng.uniform(size=(T, 2, 21)),
        local=rng.normal(scale=0.5, size=(T, 2, 21, 3)),
        local_w=rng.uniform(size=(T, 2)),
    )
    return [body, hands, cam], ev


@pytest.mark.parametrize("robust", sorted(ROBUST_CODES))
@pytest.mark.parametrize("hand_stage", [False, True])
def test_value_and_gradient_equal_the_torch_terms(case, robust: str, hand_stage: bool) -> None:
    inputs, ev = case
    s = _settings(robust, hand_stage)
    grads, values = [], []
    for fn in (
        lambda b, h, c: reference(b, h, c, ev, s),
        lambda b, h, c: LandmarkTerms.apply(b, h, c, ev, s),
    ):
        xs = [x.clone().requires_grad_(True) for x in inputs]
        value = fn(*xs)
        value.backward()
        values.append(float(value.detach()))
        grads.append([x.grad for x in xs])
    assert values[1] == pytest.approx(values[0], rel=1e-12)
    for ref, got in zip(*grads, strict=True):
        torch.testing.assert_close(got, ref, atol=GRAD_TOL * float(ref.abs().max()), rtol=0)


def test_gradient_matches_central_differences(case) -> None:
    inputs, ev = case
    s = _settings("cauchy", True)
    xs = [x[:4].clone().requires_grad_(True) for x in inputs]
    ev4 = TermEvidence(ev.K, *(np.ascontiguousarray(v[:4]) for v in ev[1:]))
    # Scaled to order 1, so the differences' rounding (~1e-16 · value / step) stays small.
    value = float(LandmarkTerms.apply(*xs, ev4, s).detach())
    assert torch.autograd.gradcheck(
        lambda b, h, c: LandmarkTerms.apply(b, h, c, ev4, s) / value, xs
    )
