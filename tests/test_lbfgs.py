"""The numpy L-BFGS: the same iterates as ``torch.optim.LBFGS`` (strong Wolfe), and the
minimum of problems with a known answer."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from retarget_framework.lbfgs import minimize


def rosenbrock(x: np.ndarray) -> tuple[float, np.ndarray]:
    a, b = x[:-1], x[1:]
    value = float(np.sum(100.0 * (b - a**2) ** 2 + (1.0 - a) ** 2))
    g = np.zeros_like(x)
    g[:-1] = -400.0 * a * (b - a**2) - 2.0 * (1.0 - a)
    g[1:] += 200.0 * (b - a**2)
    return value, g


def quadratic(seed: int, n: int = 40, log_condition: float = 5.0):
    rng = np.random.default_rng(seed)
    Q = np.linalg.qr(rng.normal(size=(n, n)))[0]
    A = Q @ np.diag(np.logspace(0, log_condition, n)) @ Q.T
    b = rng.normal(size=n)

    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        return float(0.5 * x @ A @ x - b @ x), A @ x - b

    return fun, np.linalg.solve(A, b)


def torch_lbfgs(fun, x0: np.ndarray, **options) -> tuple[np.ndarray, float]:
    x = torch.tensor(x0, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS([x], line_search_fn="strong_wolfe", **options)

    def closure():
        opt.zero_grad()
        value, grad = fun(x.detach().numpy().copy())
        x.grad = torch.from_numpy(grad)
        return torch.tensor(value, dtype=torch.float64)

    opt.step(closure)
    return x.detach().numpy(), float(fun(x.detach().numpy())[0])


OPTIONS = (
    {"max_iter": 5},
    {"max_iter": 30, "history_size": 20, "max_eval": 50},  # what the reconstruction uses
    {"max_iter": 60, "history_size": 5, "tolerance_grad": 1e-10, "tolerance_change": 1e-14},
)


@pytest.mark.parametrize("options", OPTIONS)
def test_same_iterates_as_torch_on_rosenbrock(options):
    x0 = np.linspace(-1.5, 1.2, 10)
    want, want_value = torch_lbfgs(rosenbrock, x0, **options)
    got = minimize(rosenbrock, x0, **options)
    # 60 iterations along Rosenbrock's valley amplify rounding (torch and numpy sum dot
    # products in different orders): 2.4e-9 apart (value 1.2e-7 relative) with torch 2.13 /
    # numpy 2.3.5; a wrong step is off by orders of magnitude more.
    np.testing.assert_allclose(got.x, want, rtol=1e-8, atol=1e-8)
    assert got.value == pytest.approx(want_value, rel=1e-6, abs=1e-12)
    assert got.start_value == rosenbrock(x0)[0]


@pytest.mark.parametrize("options", OPTIONS)
def test_same_iterates_as_torch_on_an_ill_conditioned_quadratic(options):
    fun, _ = quadratic(3)
    x0 = np.ones(40)
    want, _ = torch_lbfgs(fun, x0, **options)
    np.testing.assert_allclose(minimize(fun, x0, **options).x, want, rtol=1e-8, atol=1e-9)


def test_reaches_known_minima():
    fun, solution = quadratic(5, log_condition=3.0)
    result = minimize(fun, np.zeros(40), max_iter=500, tolerance_grad=1e-10, tolerance_change=0)
    np.testing.assert_allclose(result.x, solution, atol=1e-6)
    result = minimize(rosenbrock, np.full(6, -1.0), max_iter=500, tolerance_grad=1e-12)
    np.testing.assert_allclose(result.x, np.ones(6), atol=1e-5)
    assert result.value < 1e-10 < result.start_value


def test_stationary_start_is_returned_unchanged():
    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        return float(x @ x), 2.0 * x

    result = minimize(fun, np.zeros(7))
    assert result.evaluations == 1
    assert np.array_equal(result.x, np.zeros(7)) and result.value == 0.0
