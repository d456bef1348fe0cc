"""The lift's choice of candidates over time: priors traded against switching."""

from __future__ import annotations

import numpy as np

from retarget_plugins.observers.lift2d.viterbi import viterbi


def test_viterbi_trades_priors_against_switching() -> None:
    T = 6
    points = np.zeros((1, T, 2, 1, 3))
    points[0, :, 1, 0, 0] = 1.0  # state 1 sits 1 m from state 0
    cost = np.zeros((1, T, 2))
    cost[0, :3, 1] = 5.0  # state 0 preferred first, state 1 later
    cost[0, 3:, 0] = 5.0
    # Switching once (1 / 0.5² = 4) beats staying (3 × 5 = 15)...
    np.testing.assert_array_equal(viterbi(cost, points, 0.5)[0], [0, 0, 0, 1, 1, 1])
    # ...unless switching costs more than the priors (1 / 0.2² = 25).
    assert len(set(viterbi(cost, points, 0.2)[0])) == 1
    # NaN points add no transition cost.
    points[0, 3] = np.nan
    np.testing.assert_array_equal(viterbi(cost, points, 0.2)[0], [0, 0, 0, 1, 1, 1])
