"""The human-model ABC (retarget_framework/stages/human_model.py): what a model that
overrides only ``forward`` inherits: arrays in and out, the vector-Jacobian product through
torch autograd, and no sequence constants."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from retarget_framework.errors import InputError
from retarget_framework.stages.human_model import HumanLandmarks, HumanModel

T = 4
ROWS = torch.arange(1.0, 8.0)  # body row k is (k + 1) * a


class Linear(HumanModel):
    """body[t, k] = (k + 1) a[t]; every hand landmark = b[t]² (a known Jacobian)."""

    def parameter_sizes(self) -> dict[str, int]:
        return {"a": 3, "b": 3}

    def forward(self, params: dict[str, torch.Tensor]) -> HumanLandmarks:
        a, b = params["a"], params["b"]
        body = ROWS.to(a.dtype)[None, :, None] * a[:, None, :]
        hands = (b**2)[:, None, None, :].expand(-1, 2, 21, -1)
        return HumanLandmarks(body, hands)

    def initialise(self, observations):  # type: ignore[no-untyped-def]
        raise AssertionError("these tests build no motion from observations")


def test_forward_vjp_gives_float64_landmarks_and_the_chain_rule(rng) -> None:
    a, b = rng.normal(size=(T, 3)), rng.normal(size=(T, 3))
    body, hands, vjp = Linear().forward_vjp({"a": a, "b": b}, ("a", "b"))
    assert body.dtype == hands.dtype == np.float64
    np.testing.assert_allclose(body, np.arange(1.0, 8.0)[None, :, None] * a[:, None, :])
    np.testing.assert_allclose(hands, np.broadcast_to((b**2)[:, None, None, :], (T, 2, 21, 3)))
    g_body, g_hands = rng.normal(size=body.shape), rng.normal(size=hands.shape)
    grads = vjp(g_body, g_hands)
    np.testing.assert_allclose(grads["a"], np.einsum("k,tkx->tx", np.arange(1.0, 8.0), g_body))
    np.testing.assert_allclose(grads["b"], 2.0 * b * g_hands.sum(axis=(1, 2)))


def test_an_input_the_landmarks_do_not_use_has_zero_gradient(rng) -> None:
    params = {"a": rng.normal(size=(T, 3)), "b": rng.normal(size=(T, 3)), "c": np.ones((T, 2))}
    body, hands, vjp = Linear().forward_vjp(params, ("a", "b", "c"))
    grads = vjp(np.ones(body.shape), np.ones(hands.shape))
    assert set(grads) == {"a", "b", "c"}
    np.testing.assert_array_equal(grads["c"], np.zeros((T, 2)))
    assert grads["c"].dtype == grads["a"].dtype == np.float64


def test_forward_vjp_runs_in_the_dtype_of_the_arrays_given(rng) -> None:
    a = rng.normal(size=(T, 3)).astype(np.float32)
    body, _, vjp = Linear().forward_vjp({"a": a, "b": a.copy()}, ("a", "b"))
    assert body.dtype == np.float64
    np.testing.assert_array_equal(
        body, (np.arange(1, 8, dtype=np.float32)[None, :, None] * a[:, None, :]).astype(np.float64)
    )
    assert vjp(np.ones(body.shape), np.zeros((T, 2, 21, 3)))["a"].dtype == np.float64


def test_a_model_without_constants_has_an_empty_state_and_refuses_one() -> None:
    model = Linear()
    assert model.state() == {}
    assert model.with_state({}) is model
    with pytest.raises(InputError, match=r"constants \['shape'\] but Linear\(.*\) keeps none"):
        model.with_state({"shape": np.zeros(3)})
    assert repr(model) == "Linear({'a': 3, 'b': 3})"
