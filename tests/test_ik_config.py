"""The solvers' shared options: their check (every solver applying it is in
``tests/plugins/solvers/test_solver_contract.py``)."""

from __future__ import annotations

import pytest

from retarget_framework.errors import ConfigError
from retarget_framework.ik.config import SolverConfig, check_solver_config


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        ("branches", 0, "solver.branches must be >= 1"),
        ("branch_tolerance", -1.0, "solver.branch_tolerance must be >= 0"),
        ("screen_tolerance", float("nan"), "solver.screen_tolerance must be >= 0"),
    ],
)
def test_schedule_options_are_validated(option, value, message):
    with pytest.raises(ConfigError, match=message):
        check_solver_config(SolverConfig(**{option: value}))
