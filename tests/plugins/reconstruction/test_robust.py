"""The robust losses: their defining values, a slope that is their derivative, and the
array form equal to the compiled scalar one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from retarget_plugins.reconstruction.robust import ROBUST_CODES, rho, rho_array

STEP = 1e-6  # central-difference step in s
SLOPE_TOL = 1e-8  # relative


@pytest.mark.parametrize("robust", sorted(ROBUST_CODES))
def test_each_loss_is_quadratic_at_zero(robust: str) -> None:
    assert rho(0.0, ROBUST_CODES[robust]) == (0.0, 1.0)


@pytest.mark.parametrize(
    ("robust", "s", "expected"),
    [
        ("cauchy", math.e - 1.0, 1.0),
        ("cauchy", 3.0, math.log(4.0)),
        ("huber", 0.25, 0.25),
        ("huber", 1.0, 1.0),
        ("huber", 9.0, 5.0),  # 2 · 3 − 1: linear in the residual norm past 1
        ("l2", 9.0, 9.0),
    ],
)
def test_defining_values(robust: str, s: float, expected: float) -> None:
    assert rho(s, ROBUST_CODES[robust])[0] == pytest.approx(expected, rel=1e-15)


@pytest.mark.parametrize("robust", sorted(ROBUST_CODES))
def test_slope_is_the_derivative(robust: str, rng: np.random.Generator) -> None:
    code = ROBUST_CODES[robust]
    for s in (*rng.uniform(0.01, 0.99, 5), *rng.uniform(1.01, 50.0, 5)):
        up, down = rho(s + STEP, code)[0], rho(s - STEP, code)[0]
        assert rho(s, code)[1] == pytest.approx((up - down) / (2 * STEP), rel=SLOPE_TOL)


@pytest.mark.parametrize("robust", sorted(ROBUST_CODES))
def test_array_form_is_the_scalar_loss(robust: str, rng: np.random.Generator) -> None:
    """Equal to the last bit: numpy's ``log1p`` and the compiled one may round apart."""
    code = ROBUST_CODES[robust]
    s = np.concatenate([rng.exponential(2.0, size=60), [0.0, 1.0, np.inf]]).reshape(3, 3, 7)
    value, slope = rho_array(s, code)
    assert value.shape == slope.shape == s.shape
    expected = np.array([rho(x, code) for x in s.ravel()]).reshape(*s.shape, 2)
    np.testing.assert_array_max_ulp(value, expected[..., 0], maxulp=1)
    assert np.array_equal(slope, expected[..., 1])
