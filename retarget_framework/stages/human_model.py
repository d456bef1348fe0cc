"""Differentiable human models (torch)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import torch


class HumanLandmarks(NamedTuple):
    """Landmarks produced by a human model, camera coordinates [m], batched over frames."""

    body: torch.Tensor  # (T, 7, 3): neck, L/R shoulder, L/R elbow, L/R wrist
    hands: torch.Tensor  # (T, 2, 21, 3) OpenPose order


class HumanModel(ABC):
    """A differentiable articulated upper body with hands."""

    @abstractmethod
    def parameter_sizes(self) -> dict[str, int]:
        """Per-frame parameter blocks this model takes: name -> size."""

    @abstractmethod
    def forward(self, params: dict[str, torch.Tensor]) -> HumanLandmarks:
        """Landmarks for a batch of per-frame parameters (each tensor (T, size))."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.parameter_sizes()})"
