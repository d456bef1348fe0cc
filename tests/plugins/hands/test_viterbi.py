"""Viterbi with switching penalty and minimum dwell: exact against brute force."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from retarget_framework.errors import ConfigError
from retarget_plugins.hands.viterbi import check_decoder_options, run_lengths, viterbi

SCORE_TOL = 1e-9


def _objective(L: np.ndarray, path: np.ndarray, penalty: float) -> float:
    return float(L[np.arange(len(path)), path].sum() - penalty * np.count_nonzero(np.diff(path)))


def test_matches_exhaustive_search(rng: np.random.Generator) -> None:
    for _ in range(150):
        T, S, D = int(rng.integers(1, 8)), int(rng.integers(1, 4)), int(rng.integers(1, 4))
        penalty = float(rng.uniform(0.0, 2.0))
        L = rng.normal(size=(T, S))
        best = max(
            _objective(L, np.array(p), penalty)
            for p in itertools.product(range(S), repeat=T)
            if run_lengths(np.array(p)).min() >= min(D, T)
        )
        decoded = viterbi(L, penalty, D)
        assert run_lengths(decoded.path).min() >= min(D, T)
        assert _objective(L, decoded.path, penalty) == pytest.approx(best, abs=SCORE_TOL)
        assert decoded.score == pytest.approx(best, abs=SCORE_TOL)


def test_short_blips_are_removed_and_long_runs_kept() -> None:
    truth = np.array([0] * 20 + [1] * 20)
    L = np.where(np.arange(2)[None] == truth[:, None], 0.0, -3.0)
    L[5:7] = L[5:7, ::-1]  # a two-frame misclassification
    path = viterbi(L, switch_penalty=1.0, min_dwell=4).path
    np.testing.assert_array_equal(path, truth)
    # Without dwell and penalty the decoder is the per-frame argmax.
    np.testing.assert_array_equal(viterbi(L, 0.0, 1).path, np.argmax(L, axis=1))


def test_forbidden_states_are_never_chosen() -> None:
    L = np.zeros((10, 3))
    L[:, 2] = 5.0
    L[3:, 2] = -np.inf
    path = viterbi(L, 0.0, 3).path
    assert np.all(path[3:] != 2)


@pytest.mark.parametrize(("penalty", "dwell"), [(-1.0, 3), (float("nan"), 3), (1.0, 0), (1.0, 2.5)])
def test_bad_options_raise_config_errors(penalty: float, dwell: int) -> None:
    with pytest.raises(ConfigError, match="hands"):
        check_decoder_options(penalty, dwell, owner="hands")
