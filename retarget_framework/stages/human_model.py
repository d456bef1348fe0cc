"""Differentiable human models (torch)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import torch

from retarget_framework.types import Observations

# Rows of HumanLandmarks.body.
BODY_LANDMARKS: tuple[str, ...] = (
    "neck",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
)


class HumanLandmarks(NamedTuple):
    """Landmarks produced by a human model, camera coordinates [m], batched over frames."""

    body: torch.Tensor  # (T, 7, 3): BODY_LANDMARKS (neck, L/R shoulder, L/R elbow, L/R wrist)
    hands: torch.Tensor  # (T, 2, 21, 3) OpenPose order; landmark 0 is the wrist


class HumanModel(ABC):
    """A differentiable articulated upper body with hands.

    ``forward`` takes a dict of per-frame tensors, frames first: the optimisable blocks
    named by :meth:`parameter_sizes` plus the model's fixed per-frame inputs (e.g. the root
    pose). :meth:`initialise` fixes the sequence-level constants (shape, scale) from the
    observations and returns a complete input dict reproducing the frame-wise
    initialisation, so a reconstructor can optimise any model without knowing its inputs.
    """

    @abstractmethod
    def parameter_sizes(self) -> dict[str, int]:
        """Optimisable per-frame blocks: name -> values per frame (tensor (T, ...))."""

    @abstractmethod
    def forward(self, params: dict[str, torch.Tensor]) -> HumanLandmarks:
        """Landmarks for a batch of per-frame parameters (each tensor frames first)."""

    @abstractmethod
    def initialise(self, observations: Observations) -> dict[str, torch.Tensor]:
        """Fix the sequence's constants and return the inputs reproducing its initialisation.

        Raises :class:`~retarget_framework.errors.InputError` when the observations lack
        what the model needs, naming the sequence and the missing part.
        """

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.parameter_sizes()})"
