"""The paper's Table I reconstruction baselines besides ``framewise``.

- ``video_level`` (SAM-Body4D's role): the human model fitted to the video-level body
  observations only — body 2D keypoints, arm and camera temporal terms, priors — with
  the hands left at their frame-wise initialisation (no hand-tracker evidence).
- ``late_fusion`` (late Dyn-HaMR attachment): the frame-wise body, with the hand
  tracker's observed wrist-local geometry grafted onto the body's wrist wherever the
  tracker saw the hand (the frame-wise hand elsewhere). Nothing is optimised, so the
  local 3D residual is zero by construction where grafted (the paper reports N/A).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from retarget_framework.errors import InputError
from retarget_framework.stages.human_model import HumanModel
from retarget_framework.stages.reconstructor import Reconstructor
from retarget_framework.types import HumanMotion, Observations
from retarget_plugins.reconstruction.configs import UnifiedScales, UnifiedWeights, body_only_weights
from retarget_plugins.reconstruction.framewise import Framewise
from retarget_plugins.reconstruction.unified.reconstructor import Unified


class VideoLevel(Unified):
    """Arms and camera fitted to body 2D; hands held at the frame-wise initialisation."""

    option = "video_level"
    _hands_released = False

    def __init__(
        self,
        human: HumanModel,
        weights: Mapping[str, float] | UnifiedWeights | None = None,
        scales: Mapping[str, float] | UnifiedScales | None = None,
        robust: str = "cauchy",
        arm_iterations: int = 30,
        threads: int = 1,
    ) -> None:
        # Unset weights are the baseline's, not unified's.
        if weights is None:
            weights = body_only_weights()
        elif isinstance(weights, Mapping):
            weights = {**dataclasses.asdict(body_only_weights()), **weights}
        super().__init__(
            human,
            weights=weights,
            scales=scales,
            robust=robust,
            arm_iterations=arm_iterations,
            hand_iterations=0,
            threads=threads,
            hand_init="framewise",
        )
        # Video-level body observations only: the hand tracker never enters.
        self.weights: UnifiedWeights = dataclasses.replace(self.weights, hand_2d=0.0, hand_3d=0.0)

    def reconstruct(self, observations: Observations) -> HumanMotion:
        if observations.body_2d is None:
            raise InputError(
                f"sequence {observations.sequence!r}: reconstruction=video_level needs body 2D "
                f"keypoints, which sources {list(observations.sources)} do not give"
            )
        return super().reconstruct(observations)

    def __repr__(self) -> str:
        return f"VideoLevel(arm_iterations={self.arm_iterations}, robust={self.robust!r})"


class LateFusion(Reconstructor):
    """Frame-wise body plus the tracker's local hands grafted at the body's wrists."""

    def reconstruct(self, observations: Observations) -> HumanMotion:
        obs = observations
        if obs.hand_local_3d is None:
            raise InputError(
                f"sequence {obs.sequence!r}: reconstruction=late_fusion needs wrist-local 3D "
                f"hands (a hand tracker), which sources {list(obs.sources)} do not give"
            )
        body = Framewise(option="late_fusion").reconstruct(obs)
        conf = np.ones((obs.frames, 2)) if obs.hand_local_conf is None else obs.hand_local_conf
        seen = (conf > 0) & np.all(np.isfinite(obs.hand_local_3d), axis=(2, 3)) & obs.valid[:, None]
        grafted = body.wrists[:, :, None] + np.where(seen[..., None, None], obs.hand_local_3d, 0.0)
        hands = np.where(seen[..., None, None], grafted, body.hands)
        return dataclasses.replace(
            body,
            hands=hands,
            hand_valid=body.hand_valid | seen,
            notes=(*body.notes, f"late_fusion: tracker hands grafted on {int(seen.sum())} hands"),
        )
