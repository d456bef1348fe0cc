"""The shared objective (:class:`FrameObjective`, the ``pinocchio`` solver's): its
Jacobians against central differences, and fixed joints' columns.

The pinocchio solver's own contract (round trip, limits, determinism, ...) is the one
every solver keeps: ``test_solver_contract.py``.
"""

from __future__ import annotations

import numpy as np
import pytest
from objective_cases import random_frame_targets, well_conditioned

from retarget_framework.objective import FrameObjective
from retarget_framework.objective_terms import ALL_TERMS, ObjectiveWeights

FD_STEP_RAD = 1e-6  # central-difference step [rad]
FD_TOLERANCE = 1e-5  # |analytic - numeric| per Jacobian entry
FD_CONFIGURATIONS = 25


@pytest.mark.parametrize("term", [*ALL_TERMS, "regularization"])
def test_objective_jacobian_matches_central_differences(haier, rng, term):
    objective = FrameObjective(haier, ObjectiveWeights())
    free = np.ones(haier.arm_dof, dtype=bool)
    terms = () if term == "regularization" else (term,)
    regularize = term == "regularization"
    checked = 0
    while checked < FD_CONFIGURATIONS:
        q = rng.uniform(haier.arm_lower, haier.arm_upper)
        ft = random_frame_targets(rng)
        if not well_conditioned(objective, q, ft):
            continue
        anchor = rng.uniform(haier.arm_lower, haier.arm_upper)
        r, J = objective.evaluate(q, ft, terms, free, anchor, regularize=regularize)
        assert J is not None and J.shape == (r.size, haier.arm_dof) and r.size > 0
        numeric = np.empty_like(J)
        for k in range(haier.arm_dof):
            step = np.zeros(haier.arm_dof)
            step[k] = FD_STEP_RAD
            rp, _ = objective.evaluate(
                q + step, ft, terms, free, anchor, jacobians=False, regularize=regularize
            )
            rm, _ = objective.evaluate(
                q - step, ft, terms, free, anchor, jacobians=False, regularize=regularize
            )
            numeric[:, k] = (rp - rm) / (2.0 * FD_STEP_RAD)
        np.testing.assert_allclose(J, numeric, atol=FD_TOLERANCE, rtol=0.0, err_msg=term)
        checked += 1


def test_objective_jacobian_zeroes_fixed_columns(haier, rng):
    objective = FrameObjective(haier, ObjectiveWeights())
    q = rng.uniform(haier.arm_lower, haier.arm_upper)
    free = rng.uniform(size=haier.arm_dof) < 0.5
    _, J = objective.evaluate(q, random_frame_targets(rng), ALL_TERMS, free, q)
    assert J is not None and np.all(J[:, ~free] == 0.0)
