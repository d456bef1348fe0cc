"""The exception hierarchy (retarget_framework/errors.py): one root for every error the
framework raises, and the list of valid alternatives its messages end with."""

from __future__ import annotations

import pytest

from retarget_framework import errors
from retarget_framework.errors import RetargetError, choices


@pytest.mark.parametrize(
    "error",
    [
        errors.ConfigError,
        errors.PluginError,
        errors.InputError,
        errors.RobotDescriptionError,
        errors.SolverError,
    ],
)
def test_every_error_derives_from_the_one_root(error: type[Exception]) -> None:
    assert issubclass(error, RetargetError)
    with pytest.raises(RetargetError, match="what was wrong"):
        raise error("what was wrong")


def test_choices_are_sorted_quoted_and_listed_once() -> None:
    assert choices(["placo", "batched", "pinocchio", "batched"]) == (
        "'batched', 'pinocchio', 'placo'"
    )
    assert choices(name for name in ("b", "a")) == "'a', 'b'"


def test_no_choice_says_none_is_installed() -> None:
    assert choices([]) == "(none installed)"
