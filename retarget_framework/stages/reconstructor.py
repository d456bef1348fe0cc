"""Reconstruction: observations -> one coherent human motion."""

from __future__ import annotations

from abc import ABC, abstractmethod

from retarget_framework.types import HumanMotion, Observations


class Reconstructor(ABC):
    """Turns per-frame observations into a :class:`HumanMotion` in camera coordinates."""

    @abstractmethod
    def reconstruct(self, observations: Observations) -> HumanMotion:
        """Reconstruct the sequence; raise :class:`InputError` if it lacks what is needed."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
