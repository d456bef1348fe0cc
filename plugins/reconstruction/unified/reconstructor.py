"""The :class:`Unified` reconstructor: eq. 4 minimised by L-BFGS in two stages, window by
window (the method: the package docstring, :mod:`retarget_plugins.reconstruction.unified`)."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from retarget_framework import lbfgs
from retarget_framework.errors import ConfigError, InputError, choices
from retarget_framework.stages.human_model import HumanModel
from retarget_framework.stages.reconstructor import Reconstructor
from retarget_framework.types import BODY_KEYPOINTS, HumanMotion, Observations
from retarget_plugins.reconstruction.configs import HAND_INITS, UnifiedScales, UnifiedWeights
from retarget_plugins.reconstruction.robust import ROBUST_CODES
from retarget_plugins.reconstruction.unified.evidence import (
    Evidence,
    body_3d_term,
    evidence,
    evidence_conf,
    observed_sides,
    second_difference,
    smooth_root,
)
from retarget_plugins.reconstruction.unified.results import (
    motion_from_landmarks,
    store_params,
    torch_threads,
)
from retarget_plugins.reconstruction.unified.windows import (
    MIN_WINDOW_FRAMES,
    blend,
    blend_weights,
    mean_values,
    slice_evidence,
    windows,
)
from retarget_plugins.reconstruction.unified_terms import TermEvidence, TermSettings, landmark_terms

LBFGS_HISTORY = 20
_KP = {name: i for i, name in enumerate(BODY_KEYPOINTS)}


class Unified(Reconstructor):
    """Joint optimisation of arms, hands and camera increments (the package docstring)."""

    weights: UnifiedWeights

    def __init__(
        self,
        human: HumanModel,
        weights: Mapping[str, float] | UnifiedWeights | None = None,
        scales: Mapping[str, float] | UnifiedScales | None = None,
        robust: str = "cauchy",
        arm_iterations: int = 200,
        hand_iterations: int = 200,
        threads: int = 1,
        hand_init: str = "tracker",
        window_frames: int = 512,
        window_overlap: int = 64,
        root_smoothing_frames: float = 2.0,
    ) -> None:
        if not isinstance(human, HumanModel):
            raise ConfigError(
                f"reconstruction.human must be a human model (human=rig or human=mhr), got "
                f"{type(human).__name__}; add `- human: rig` to the defaults or human=rig"
            )
        if robust not in ROBUST_CODES:
            raise ConfigError(
                f"reconstruction.robust={robust!r} is not a robust loss; valid: "
                f"{choices(ROBUST_CODES)}"
            )
        self.human = human
        self.weights: UnifiedWeights = _options(UnifiedWeights, weights, "weights")
        self.scales = _options(UnifiedScales, scales, "scales")
        for name, value in dataclasses.asdict(self.weights).items():
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"reconstruction.weights.{name} must be >= 0, got {value}")
        for name, value in dataclasses.asdict(self.scales).items():
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"reconstruction.scales.{name} must be > 0, got {value}")
        for name, value in (
            ("arm_iterations", arm_iterations),
            ("hand_iterations", hand_iterations),
        ):
            if value < 0:
                raise ConfigError(f"reconstruction.{name} must be >= 0, got {value}")
        if threads < 1:
            raise ConfigError(f"reconstruction.threads must be >= 1, got {threads}")
        if hand_init not in HAND_INITS:
            raise ConfigError(
                f"reconstruction.hand_init={hand_init!r} is not valid; valid: {choices(HAND_INITS)}"
            )
        if int(window_frames) != window_frames or window_frames < MIN_WINDOW_FRAMES:
            raise ConfigError(
                f"reconstruction.window_frames must be an integer >= {MIN_WINDOW_FRAMES}, "
                f"got {window_frames}"
            )
        # At most a third: then no frame lies in more than two windows.
        if int(window_overlap) != window_overlap or not 0 < 3 * window_overlap <= window_frames:
            raise ConfigError(
                "reconstruction.window_overlap must be an integer in [1, window_frames / 3], "
                f"got {window_overlap} (window_frames={window_frames})"
            )
        self.window_frames = int(window_frames)
        self.window_overlap = int(window_overlap)
        if not (np.isfinite(root_smoothing_frames) and root_smoothing_frames >= 0):
            raise ConfigError(
                "reconstruction.root_smoothing_frames must be >= 0 (0 = no smoothing), got "
                f"{root_smoothing_frames}"
            )
        self.root_smoothing_frames = float(root_smoothing_frames)
        self.hand_init = hand_init
        self.robust = robust
        self.arm_iterations = int(arm_iterations)
        self.hand_iterations = int(hand_iterations)
        self.threads = int(threads)

    # The name the error messages use; the baselines built on this class override it.
    option = "unified"

    def reconstruct(self, observations: Observations) -> HumanMotion:
        obs = observations
        if obs.body_2d is None and obs.hand_2d is None:
            raise InputError(
                f"sequence {obs.sequence!r}: reconstruction={self.option} needs image-space "
                f"observations (body_2d or hand_2d), which sources {list(obs.sources)} do "
                "not give; use reconstruction=framewise for 3D-only sources"
            )
        with torch_threads(self.threads):
            init = self.human.initialise(self._initialisation(obs))
            inputs, cam, summary = self._optimise(obs, init)
            with torch.no_grad():
                landmarks = self.human.forward(inputs)
        return motion_from_landmarks(
            obs,
            landmarks,
            cam,
            params=store_params(inputs, cam, evidence_conf(obs)),
            model_state=self.human.state(),
            notes=(*obs.notes, f"{self.option}: {summary}"),
        )

    def _initialisation(self, obs: Observations) -> Observations:
        """What the model is initialised from: with ``hand_init=tracker``, the hand
        tracker's wrist-local geometry placed at the frame-wise wrist where it saw the
        hand. A frame-wise body model's hands are its weakest part (orientation and
        finger noise); the per-sequence hand dimensions aggregated from them come out
        too long (noise inflates every measured phalanx), which the 2D terms would then
        explain by pushing the whole body away from the camera."""
        if self.hand_init == "framewise" or obs.hand_local_3d is None:
            return obs
        if obs.init_body_3d is None:
            return obs
        wrists = obs.init_body_3d[:, [_KP["left_wrist"], _KP["right_wrist"]]]  # (T, 2, 3)
        conf = np.ones((obs.frames, 2)) if obs.hand_local_conf is None else obs.hand_local_conf
        seen = (conf > 0) & np.all(np.isfinite(obs.hand_local_3d), axis=(2, 3))
        grafted = wrists[:, :, None] + obs.hand_local_3d
        if obs.init_hand_3d is not None:
            grafted = np.where(seen[..., None, None], grafted, obs.init_hand_3d)
        else:
            grafted = np.where(seen[..., None, None], grafted, np.nan)
        return dataclasses.replace(obs, init_hand_3d=grafted)

    # -- the optimisation ----------------------------------------------------------------

    def _optimise(
        self, obs: Observations, init: dict[str, torch.Tensor]
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, str]:
        """Optimised model inputs, camera increments (T, 3) [m] and a one-line summary."""
        if "arms" not in init or "hands" not in init:
            raise InputError(
                f"human model {self.human!r} gives no 'arms'/'hands' blocks; "
                f"reconstruction={self.option} optimises exactly those"
            )
        dtype = init["arms"].dtype
        ev = evidence(obs, dtype)
        T = obs.frames
        init = smooth_root(init, self.root_smoothing_frames)
        spans = windows(T, self.window_frames, self.window_overlap)
        fixed = {k: v.detach() for k, v in init.items() if k not in ("arms", "hands")}
        if len(spans) == 1:
            arms, hands, cam, values = self._solve(ev, init)
            summary = _summary(values)
        else:
            # Windows: each is a short sequence of its own (same model constants, its
            # slice of the initialisation and evidence); blended where they overlap.
            parts, objectives = [], []
            for a, b in spans:
                part = self._solve(slice_evidence(ev, a, b), {k: v[a:b] for k, v in init.items()})
                parts.append(part[:3])
                objectives.append(part[3])
            weights = blend_weights(spans)
            arms, hands, cam = (blend([p[i] for p in parts], spans, weights, T) for i in range(3))
            summary = (
                f"{len(spans)} windows of {self.window_frames} frames ({self.window_overlap} "
                f"shared): mean {_summary(mean_values(objectives, spans))}"
            )
        out = {**fixed, "arms": arms, "hands": hands}
        return out, cam, summary

    def _solve(
        self, ev: Evidence, init: dict[str, torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, list[tuple[float, float]]]:
        """One window's optimised arms (T, 2, A), hands (T, 2, H), camera increments
        (T, 3) [m] and each stage's (start, end) objective."""
        T = ev.body_2d.shape[0]
        dtype = init["arms"].detach().numpy().dtype  # the model's inputs keep their dtype
        arms0 = init["arms"].detach().numpy().reshape(T, 2, -1).astype(np.float64)
        hands0 = init["hands"].detach().numpy().reshape(T, 2, -1).astype(np.float64)
        fixed = {k: v.detach().numpy() for k, v in init.items() if k not in ("arms", "hands")}
        sc, w = self.scales, self.weights

        # The evidence as float64 arrays once, for the compiled landmark terms.
        ev_np = TermEvidence.of(ev)
        settings = {
            hand_stage: TermSettings(
                w_body=w.body,
                w_hand_2d=w.hand_2d,
                w_hand_3d=w.hand_3d,
                w_temporal=w.temporal,
                body_px=sc.body_px,
                hand_px=sc.hand_px,
                local_3d=sc.local_3d,
                accel_arm_m=sc.accel_arm_m,
                accel_hand_m=sc.accel_hand_m,
                accel_cam_m=sc.accel_cam_m,
                robust=ROBUST_CODES[self.robust],
                hand_points=21 if hand_stage else 1,
                local_term=hand_stage,
                hand_temporal=hand_stage,
            )
            for hand_stage in (False, True)
        }
        n_arms, n_hands = arms0.size, hands0.size
        state = {"arms": arms0.copy(), "hands": hands0.copy(), "cam": np.zeros((T, 3))}
        # A side with no evidence in any frame of the window (a hand close-up's other arm)
        # keeps its initialisation: nothing but the temporal terms would move it, and those
        # only pass on the camera increments' motion that fits the other side.
        unseen = ~observed_sides(ev)  # (2,)

        def split(x: np.ndarray, hand_stage: bool) -> tuple[np.ndarray, ...]:
            """(arms, hands, camera increments in prior units) from the stage's vector."""
            arms = x[:n_arms].reshape(arms0.shape)
            hands = x[n_arms : n_arms + n_hands].reshape(hands0.shape) if hand_stage else None
            cam_scaled = x[x.size - 3 * T :].reshape(T, 3)
            return arms, (state["hands"] if hands is None else hands), cam_scaled

        def objective(hand_stage: bool, x: np.ndarray) -> tuple[float, np.ndarray]:
            """Eq. (4) divided by T and its gradient, the stage's variables flattened
            (arms, [hands,] camera increments in units of their prior spread, so that
            L-BFGS's scalar initial Hessian fits)."""
            arms, hands, cam_scaled = split(x, hand_stage)
            wrt = ("arms", "hands") if hand_stage else ("arms",)
            body, hand_points, vjp = self.human.forward_vjp(
                {**fixed, "arms": arms.astype(dtype), "hands": hands.astype(dtype)}, wrt
            )
            # Reprojection, local hand and landmark/camera second differences (eq. 4).
            total, g_body, g_points, g_cam = landmark_terms(
                body, hand_points, cam_scaled * sc.cam_m, ev_np, settings[hand_stage]
            )
            value_3d, g_body_3d = body_3d_term(body, ev, w.body_3d, sc.body_3d_m, self.robust)
            total += value_3d
            grads = vjp(g_body + g_body_3d, g_points)
            g_arms = grads["arms"].reshape(arms0.shape)
            g_hands = grads["hands"].reshape(hands0.shape) if hand_stage else None
            g_cam_scaled = g_cam * sc.cam_m
            if w.prior > 0:
                total += w.prior * (
                    float(np.sum((arms - arms0) ** 2)) / sc.arm_rad**2
                    + float(np.sum(cam_scaled**2))
                )
                g_arms = g_arms + w.prior * 2.0 * (arms - arms0) / sc.arm_rad**2
                g_cam_scaled = g_cam_scaled + w.prior * 2.0 * cam_scaled
                if g_hands is not None:
                    total += w.prior * float(np.sum((hands - hands0) ** 2)) / sc.hand_block**2
                    g_hands = g_hands + w.prior * 2.0 * (hands - hands0) / sc.hand_block**2
            if w.temporal > 0 and T >= 3:
                D = second_difference(arms)
                total += w.temporal * float(np.sum(D**2)) / sc.accel_arm_rad**2
                gD = w.temporal * 2.0 * D / sc.accel_arm_rad**2
                g_arms = g_arms.copy()
                g_arms[:-2] += gD
                g_arms[1:-1] -= 2.0 * gD
                g_arms[2:] += gD
            # Invalid frames keep only priors and temporal terms (their observation weights
            # are zero); dividing by T keeps the λ independent of the length.
            if unseen.any():
                g_arms = np.where(unseen[None, :, None], 0.0, g_arms)
                if g_hands is not None:
                    g_hands = np.where(unseen[None, :, None], 0.0, g_hands)
            parts = [g_arms] if g_hands is None else [g_arms, g_hands]
            grad = np.concatenate([g.ravel() for g in (*parts, g_cam_scaled)])
            return total / T, grad / T

        stages = [(False, self.arm_iterations)]
        if self._hands_released:
            stages.append((True, self.hand_iterations))
        values = []
        for hand_stage, iterations in stages:
            if iterations == 0:
                continue
            parts = [state["arms"], state["hands"]] if hand_stage else [state["arms"]]
            x0 = np.concatenate([v.ravel() for v in (*parts, state["cam"])])
            result = lbfgs.minimize(
                functools.partial(objective, hand_stage),
                x0,
                max_iter=iterations,
                max_eval=int(iterations * 1.5) + 5,
                history_size=LBFGS_HISTORY,
                tolerance_grad=1e-10,
                tolerance_change=1e-14,
            )
            state["arms"], state["hands"], state["cam"] = (
                np.array(v) for v in split(result.x, hand_stage)
            )
            values.append((result.start_value, result.value))
        tensors = (
            torch.from_numpy(state["arms"].astype(dtype)),
            torch.from_numpy(state["hands"].astype(dtype)),
            torch.from_numpy((state["cam"] * sc.cam_m).astype(dtype)),
        )
        return (*tensors, values)

    # Stage 2 (hands released) runs for the full objective; the video-level baseline
    # keeps the hands at their initialisation.
    _hands_released = True


def _summary(values: list[tuple[float, float]]) -> str:
    if not values:
        return "no optimisation (zero iterations)"
    return "objective " + " -> ".join(f"{v[0]:.4g}/{v[1]:.4g}" for v in values)


def _options(cls: Any, value: Any, name: str) -> Any:
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    if not isinstance(value, Mapping):
        raise ConfigError(f"reconstruction.{name} must be a mapping, got {value!r}")
    valid = {f.name for f in dataclasses.fields(cls)}
    unknown = set(value) - valid
    if unknown:
        raise ConfigError(
            f"reconstruction.{name} has unknown keys {sorted(unknown)}; valid: {choices(valid)}"
        )
    return cls(**{k: float(v) for k, v in value.items()})
