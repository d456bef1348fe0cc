"""The project's exception hierarchy: every error the framework raises derives from one root.

Messages say what was wrong, where (file, frame, option) and what would be valid.
"""

from __future__ import annotations

from collections.abc import Iterable


class RetargetError(Exception):
    """Root of every error raised by the framework and its plugins."""


class ConfigError(RetargetError):
    """A configuration option is missing, unknown or out of range."""


class PluginError(RetargetError):
    """A plugin failed to load, registered something invalid, or is not installed."""


class InputError(RetargetError):
    """An input file or observation stream is malformed."""


class RobotDescriptionError(RetargetError):
    """A robot description is inconsistent (missing frame or joint, bad limits, bad preset)."""


class SolverError(RetargetError):
    """An IK solve failed; the offending frame and residual are attached to the message."""


def choices(valid: Iterable[str]) -> str:
    """Format valid alternatives for an error message: ``'a', 'b', 'c'``."""
    items = sorted(set(valid))
    return ", ".join(repr(v) for v in items) if items else "(none installed)"
