"""Built-in IK solver plugins: ``pinocchio``, ``placo`` and ``batched`` (same stages,
targets, limits)."""

from __future__ import annotations

from typing import Any

from retarget_framework.plugins import ConfigEntry, hookimpl


@hookimpl
def retarget_framework_register() -> list[ConfigEntry]:
    from retarget_plugins.solvers.batched import BatchedSolverConfig
    from retarget_plugins.solvers.pinocchio_solver import PinocchioSolverConfig
    from retarget_plugins.solvers.placo_solver import PlacoSolverConfig

    return [
        ConfigEntry(
            "solver",
            "pinocchio",
            PinocchioSolverConfig,
            "four-stage damped least squares, one frame at a time, on the objective's "
            "analytic Jacobians",
        ),
        ConfigEntry(
            "solver",
            "placo",
            PlacoSolverConfig,
            "four-stage Placo task-space QP (axis-align, orientation, relative position, "
            "joints, regularisation)",
        ),
        ConfigEntry(
            "solver",
            "batched",
            BatchedSolverConfig,
            "the pinocchio solver's four-stage LM vectorised over all frames x candidates "
            "(batched analytic FK and Jacobians)",
        ),
    ]


@hookimpl
def retarget_framework_check_robot(description: Any) -> Any:
    """Placo, the placo solver's library, for ``retarget-plugins check``."""
    from retarget_plugins.solvers.placo_solver import PlacoLibrary

    return PlacoLibrary
