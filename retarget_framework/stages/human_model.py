"""Differentiable human models (torch)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from retarget_framework.errors import InputError
from retarget_framework.types import Observations

if TYPE_CHECKING:  # torch is imported where a model runs, not by every plugin that imports
    import torch  # the stage ABCs: it would slow registration (benchmarks/refusal.py)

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


# Gradients of a scalar w.r.t. body (T, 7, 3) and hands (T, 2, 21, 3) -> w.r.t. inputs.
LandmarksVJP = Callable[[np.ndarray, np.ndarray], dict[str, np.ndarray]]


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

    def state(self) -> dict[str, np.ndarray]:
        """The sequence's constants that :meth:`initialise` fixed (shape, scale), as arrays;
        ``{}`` for a model that keeps none (the default). A reconstruction stores them with
        its motion (``HumanMotion.model_state``) so that another instance of the model (the
        repair's) reproduces the motion's landmarks from its params (:meth:`with_state`)."""
        return {}

    def with_state(self, state: Mapping[str, np.ndarray]) -> HumanModel:
        """A model like this one holding the constants of :meth:`state` (``self`` is not
        changed); the default keeps none and accepts only an empty state."""
        if state:
            raise InputError(
                f"the motion stores human-model constants {sorted(state)} but {self!r} "
                "keeps none: reconstruct and repair with the same human model"
            )
        return self

    def forward_vjp(
        self, params: Mapping[str, np.ndarray], wrt: tuple[str, ...]
    ) -> tuple[np.ndarray, np.ndarray, LandmarksVJP]:
        """:meth:`forward` on arrays, and its vector-Jacobian product.

        Returns the body (T, 7, 3) and hands (T, 2, 21, 3) [m] as float64 arrays and a
        function mapping a scalar's gradients with respect to them to its gradients with
        respect to the inputs named in ``wrt`` (arrays shaped like those inputs, float64).
        This is how optimisers that run on numpy (:mod:`retarget_framework.lbfgs`) use a
        model. The default goes through torch autograd on :meth:`forward`, in the dtype of
        the arrays given; a model with compiled derivatives overrides it.
        """
        import torch

        tensors = {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in params.items()}
        for name in wrt:
            tensors[name].requires_grad_(True)
        with torch.enable_grad():
            landmarks = self.forward(tensors)

        def vjp(g_body: np.ndarray, g_hands: np.ndarray) -> dict[str, np.ndarray]:
            outputs = (landmarks.body, landmarks.hands)
            grads = torch.autograd.grad(
                outputs,
                [tensors[name] for name in wrt],
                [
                    torch.from_numpy(np.ascontiguousarray(g)).to(o.dtype)
                    for g, o in zip((g_body, g_hands), outputs, strict=True)
                ],
                allow_unused=True,
            )
            return {
                name: (np.zeros(tensors[name].shape) if g is None else g.numpy().astype(np.float64))
                for name, g in zip(wrt, grads, strict=True)
            }

        body, hands = (x.detach().numpy().astype(np.float64) for x in landmarks)
        return body, hands, vjp

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.parameter_sizes()})"
