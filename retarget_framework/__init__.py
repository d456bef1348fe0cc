"""Geometry-preserving human-to-robot upper-body retargeting (see DESIGN.md)."""

from retarget_framework.errors import (
    ConfigError,
    InputError,
    PluginError,
    RetargetError,
    RobotDescriptionError,
    SolverError,
)

__all__ = [
    "ConfigError",
    "InputError",
    "PluginError",
    "RetargetError",
    "RobotDescriptionError",
    "SolverError",
]
__version__ = "0.1.0"
