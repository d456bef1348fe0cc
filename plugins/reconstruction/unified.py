"""``unified``: the paper's joint body--hand optimisation of one human-model state (eq. 4).

One differentiable human model (``human=rig`` or ``human=mhr``) is fitted to every
observation of a sequence at once. The optimised variables are exactly the paper's: the
20 bilateral clavicle-to-wrist parameters (``arms`` (T, 2, 10)), the two 54-dim hand
blocks (``hands`` (T, 2, 54)) and per-frame camera-translation increments
(``cam_increments`` (T, 3) [m], added to every landmark in camera coordinates); every
other model input (root orientation and translation, shape) stays at the model's
frame-wise initialisation (:meth:`HumanModel.initialise`), the root smoothed in time
(:func:`smooth_root`): every segment direction in the camera frame turns with it.

Objective (per frame, averaged over the sequence so weights do not depend on its length)::

    L = λ_b Σ c^b ρ(|Π(J^b) − û^b|² / σ_b²)            body 2D reprojection
      + λ_b3 Σ c^B ρ(|(J^b − J^n) − (X^b − X^n)|² / σ_B²)   frame-wise 3D body (not in
                                                        the paper: arms relative to the neck)
      + λ_2D Σ c^h ρ(|Π(J^h) − û^h|² / σ_h²)           21-point hand 2D reprojection
      + λ_3D Σ c^l ρ(|J̄^h − X̄^h|² / σ_3D²)            palm-normalised local hand (eq. 3)
      + λ_p (|Δarms|²/σ_arm² + |Δhands|²/σ_hand² + |Δcam|²/σ_cam²)     priors
      + λ_t (|D²arm joints|²/σ_a² + |D²hand|²/σ_ah² + |D²cam|²/σ_ac²    temporal
             + |D²arms|²/σ_aθ²)

with ρ a robust loss on the normalised squared residual (:mod:`.robust`; Cauchy
``log(1 + s)`` by default) and D² the second difference ``P_{t+1} − 2 P_t + P_{t−1}``, of the arm
landmarks and of the arm parameters themselves (the forearm twist and wrist angles move
no arm landmark: without their own term the palm orientation follows per-frame noise).
Every σ is the residual's expected size, so ``s = 1`` is "one typical error" and the λ are relative
trust. Two stages, as in the paper: (1) arms and camera only, on body 2D and the hand
tracker's wrist, so the wrist evidence positions the whole shoulder--elbow--wrist chain;
(2) the hand blocks released, with the complete 21-point 2D and local 3D hand terms.

The paper's eq. 4 has no 3D body term: its depth evidence is the body 2D, the bone lengths
and the priors and temporal terms around the frame-wise initialisation. With the frame-wise
3D body's arm landmarks as evidence (relative to its neck, so its absolute depth drift
does not count; ``weights.body_3d=0`` is the paper's objective), the realistic demo's true
arm directions are 40 % closer (README, "Reproducing the paper"); observers whose 3D body
is lifted from 2D mark it as no evidence (``Observations.init_body_3d_conf`` = 0).

Each stage is L-BFGS with a fixed iteration budget over all frames of a sequence at
once: one evaluation is one batched forward/backward of the model, and the temporal
terms couple only neighbouring frames. The landmark terms are one compiled kernel with
their closed-form gradient (:mod:`.unified_terms`), and the rig's forward is compiled the
same way (:mod:`~retarget_plugins.human.rig.kinematics`): as torch operations both were
per-operation overhead, a fixed cost per evaluation whatever the sequence's length. A
sequence longer than :attr:`UnifiedConfig.window_frames` is solved in overlapping temporal
windows blended at the seams (:func:`windows`, :func:`blend_weights`): one L-BFGS over
every frame shares one step length among them all, so in the fixed budget it converges
less the longer the sequence, and its memory grows with the whole sequence; windows cost
the same per frame at any length and converge like a short sequence. Torch runs
single-threaded (:attr:`UnifiedConfig.threads`): the model's many small batched ops are
faster on one thread than on two here. ``benchmarks/reconstruction.py`` ("Measured")
holds the figures.

``HumanMotion.params`` of the result carries the model inputs (``arms``, ``hands``,
``cam_increments`` and the fixed ones, e.g. ``root_rotation``, ``root_translation``),
the per-frame hand-tracker confidence ``hand_confidence`` (T, 2), and, for a model whose
per-sequence shape lives in the model (the rig), that shape as ``shape.<field>`` arrays,
so that a repairer can regenerate the landmarks through the same model
(:func:`regenerate`).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import Any, NamedTuple, TypeVar

import numpy as np
import torch

from retarget_framework import lbfgs
from retarget_framework.errors import ConfigError, InputError, choices
from retarget_framework.rotations import smooth_rotations
from retarget_framework.stages.human_model import BODY_LANDMARKS, HumanLandmarks, HumanModel
from retarget_framework.stages.reconstructor import Reconstructor
from retarget_framework.temporal import gaussian_smooth_valid
from retarget_framework.types import (
    BODY_KEYPOINTS,
    HAND_MCP,
    HAND_WRIST,
    HumanMotion,
    Observations,
)
from retarget_plugins.reconstruction.configs import (
    CAM_INCREMENTS,
    HAND_CONFIDENCE,
    HAND_INITS,
    NON_MODEL_KEYS,
    UnifiedScales,
    UnifiedWeights,
)
from retarget_plugins.reconstruction.framewise import observed_hips
from retarget_plugins.reconstruction.robust import ROBUST_CODES, rho_array
from retarget_plugins.reconstruction.unified_terms import (
    PALM_SCALE_EPS_M,
    TermEvidence,
    TermSettings,
    landmark_terms,
)

LBFGS_HISTORY = 20
ArrayOrTensor = TypeVar("ArrayOrTensor", np.ndarray, torch.Tensor)
MIN_WINDOW_FRAMES = 16  # shorter windows leave the temporal terms too little context
# Model rows of BODY_LANDMARKS -> the observers' BODY_KEYPOINTS columns.
_BODY_OBS = tuple(BODY_KEYPOINTS.index(name) for name in BODY_LANDMARKS)
_KP = {name: i for i, name in enumerate(BODY_KEYPOINTS)}
ARM_ROWS = tuple(range(1, len(BODY_LANDMARKS)))  # shoulders, elbows, wrists (not the neck)


class Evidence(NamedTuple):
    """Observations as tensors; missing entries have zero weight (and zero values)."""

    K: torch.Tensor  # (3, 3) intrinsics [px]
    body_2d: torch.Tensor  # (T, 7, 2) BODY_LANDMARKS rows [px]
    body_w: torch.Tensor  # (T, 7) confidence × validity
    hand_2d: torch.Tensor  # (T, 2, 21, 2) [px]
    hand_w: torch.Tensor  # (T, 2, 21)
    local: torch.Tensor  # (T, 2, 21, 3) palm-normalised observed local hand
    local_w: torch.Tensor  # (T, 2)
    hand_conf: np.ndarray  # (T, 2) per-frame hand-tracker confidence
    body_3d: np.ndarray  # (T, 6, 3) frame-wise 3D arm landmarks minus its neck [m]
    body_3d_w: np.ndarray  # (T, 6) confidence × validity of each (its neck's included)


def _finite_or_zero(x: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(x), x, 0.0)


def normalise_local(hands: torch.Tensor) -> torch.Tensor:
    """Eq. 3: wrist-centred hand landmarks (..., 21, 3) divided by the palm scale."""
    local = hands - hands[..., HAND_WRIST : HAND_WRIST + 1, :]
    scale = torch.linalg.vector_norm(local[..., list(HAND_MCP), :], dim=-1).mean(-1)
    return local / scale.clamp_min(PALM_SCALE_EPS_M)[..., None, None]


def smooth_root(init: dict[str, torch.Tensor], sigma_frames: float) -> dict[str, torch.Tensor]:
    """``init`` with ``root_rotation`` (T, 3, 3) and ``root_translation`` (T, 3) smoothed
    by a Gaussian of ``sigma_frames`` along time (see ``root_smoothing_frames``).

    Rotations by :func:`~retarget_framework.rotations.smooth_rotations` (the chordal
    mean within the kernel), translations by the same normalised convolution. Non-finite
    frames do not contribute and stay as they are; other entries of ``init`` are
    returned unchanged.
    """
    if sigma_frames <= 0 or "root_rotation" not in init:
        return init
    out = dict(init)
    for key in ("root_rotation", "root_translation"):
        if key not in init:
            continue
        value = init[key].detach()
        x = value.numpy()
        ok = np.all(np.isfinite(x.reshape(x.shape[0], -1)), axis=1)
        if ok.sum() < 3:
            continue
        if key == "root_rotation":
            smooth = smooth_rotations(x, sigma_frames, ok)
        else:
            smooth = gaussian_smooth_valid(x, sigma_frames, ok)
        out[key] = torch.as_tensor(smooth, dtype=value.dtype)
    return out


def second_difference(x: ArrayOrTensor) -> ArrayOrTensor:
    """(T−2, ...) P_{t+1} − 2 P_t + P_{t−1} along the first axis."""
    return x[2:] - 2.0 * x[1:-1] + x[:-2]


def evidence(obs: Observations, dtype: torch.dtype) -> Evidence:
    """The observations' tensors and weights (zero where absent, invalid or non-finite)."""
    T = obs.frames
    valid = obs.valid.astype(np.float64)

    def t(a: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(np.asarray(a, dtype=np.float64), dtype=dtype)

    if obs.body_2d is not None:
        b2 = obs.body_2d[:, list(_BODY_OBS)]
        bc = np.ones(b2.shape[:2]) if obs.body_2d_conf is None else obs.body_2d_conf
        bc = bc[:, list(_BODY_OBS)] if bc.shape[1] != b2.shape[1] else bc
        bw = bc * np.all(np.isfinite(b2), axis=-1) * valid[:, None]
    else:
        b2, bw = np.zeros((T, len(BODY_LANDMARKS), 2)), np.zeros((T, len(BODY_LANDMARKS)))
    if obs.hand_2d is not None:
        h2 = obs.hand_2d
        hc = np.ones(h2.shape[:3]) if obs.hand_2d_conf is None else obs.hand_2d_conf
        hw = hc * np.all(np.isfinite(h2), axis=-1) * valid[:, None, None]
    else:
        h2, hw = np.zeros((T, 2, 21, 2)), np.zeros((T, 2, 21))
    if obs.hand_local_3d is not None:
        local_np = obs.hand_local_3d
        lc = np.ones((T, 2)) if obs.hand_local_conf is None else obs.hand_local_conf
        finite = np.all(np.isfinite(local_np), axis=(2, 3))
        lw = lc * finite * valid[:, None]
        local = normalise_local(t(_finite_or_zero(local_np)))
        local = torch.where(t(finite)[..., None, None] > 0, local, 0.0)
    else:
        local, lw = torch.zeros(T, 2, 21, 3, dtype=dtype), np.zeros((T, 2))
    # One confidence per hand and frame for the repairer: the tracker's best evidence.
    hand_conf = np.maximum(hw.mean(axis=-1), lw)
    body_3d, body_3d_w = _body_3d_evidence(obs)
    return Evidence(
        K=t(obs.intrinsics),
        body_2d=t(_finite_or_zero(b2)),
        body_w=t(bw),
        hand_2d=t(_finite_or_zero(h2)),
        hand_w=t(hw),
        local=local,
        local_w=t(lw),
        hand_conf=np.clip(hand_conf, 0.0, 1.0),
        body_3d=body_3d,
        body_3d_w=body_3d_w,
    )


def _body_3d_evidence(obs: Observations) -> tuple[np.ndarray, np.ndarray]:
    """(T, 6, 3) the frame-wise 3D body's shoulders, elbows and wrists minus its neck [m],
    and (T, 6) their weights: ``init_body_3d_conf`` (1 where the observer gives none) of
    the point and of the neck, zero where either is not finite or the frame is invalid."""
    T, rows = obs.frames, list(_BODY_OBS)
    if obs.init_body_3d is None:
        return np.zeros((T, len(ARM_ROWS), 3)), np.zeros((T, len(ARM_ROWS)))
    points = np.asarray(obs.init_body_3d, dtype=np.float64)[:, rows]  # (T, 7, 3)
    conf = (
        np.ones((T, len(rows)))
        if obs.init_body_3d_conf is None
        else np.asarray(obs.init_body_3d_conf, dtype=np.float64)[:, rows]
    )
    w = conf * np.all(np.isfinite(points), axis=-1) * obs.valid[:, None]
    rel = points[:, 1:] - points[:, :1]
    weight = w[:, 1:] * w[:, :1]
    return _finite_or_zero(rel) * (weight > 0)[..., None], weight


def body_3d_term(
    body: np.ndarray, ev: Evidence, weight: float, sigma_m: float, robust: str
) -> tuple[float, np.ndarray]:
    """λ_3D^b Σ c ρ(|(J_j − J_neck) − (X_j − X_neck)|² / σ²) over the arm landmarks and
    frames, and its gradient with respect to the model's body landmarks ``body``
    (T, 7, 3) [m] (camera-translation free: the camera increments cancel in the
    differences). The frame-wise 3D body is the only evidence of the arms' depth that
    2D keypoints do not give (the paper's eq. 4 has no such term; ``weights.body_3d=0``
    switches it off)."""
    grad = np.zeros(body.shape, dtype=np.float64)
    if weight <= 0 or not np.any(ev.body_3d_w > 0):
        return 0.0, grad
    r = (body[:, 1:] - body[:, :1]) - ev.body_3d  # (T, 6, 3)
    s = np.sum(r * r, axis=-1) / sigma_m**2
    rho, drho = rho_array(s, ROBUST_CODES[robust])
    value = weight * float(np.sum(ev.body_3d_w * rho))
    g = (weight * ev.body_3d_w * drho * 2.0 / sigma_m**2)[..., None] * r
    grad[:, 1:] = g
    grad[:, 0] = -g.sum(axis=1)
    return value, grad


@contextmanager
def _torch_threads(n: int) -> Iterator[None]:
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


class Unified(Reconstructor):
    """Joint optimisation of arms, hands and camera increments (module docstring)."""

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
        with _torch_threads(self.threads):
            init = self.human.initialise(self._initialisation(obs))
            inputs, cam, summary = self._optimise(obs, init)
            with torch.no_grad():
                landmarks = self.human.forward(inputs)
        return motion_from_landmarks(
            obs,
            landmarks,
            cam,
            params=_store_params(inputs, cam, evidence_conf(obs)),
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
                part = self._solve(_slice_evidence(ev, a, b), {k: v[a:b] for k, v in init.items()})
                parts.append(part[:3])
                objectives.append(part[3])
            weights = blend_weights(spans)
            arms, hands, cam = (_blend([p[i] for p in parts], spans, weights, T) for i in range(3))
            summary = (
                f"{len(spans)} windows of {self.window_frames} frames ({self.window_overlap} "
                f"shared): mean {_summary(_mean_values(objectives, spans))}"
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
        unseen = ~_observed_sides(ev)  # (2,)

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


def _mean_values(
    values: list[list[tuple[float, float]]], spans: list[tuple[int, int]]
) -> list[tuple[float, float]]:
    """Each stage's (start, end) objective averaged over windows, weighted by length."""
    if not values or not values[0]:
        return []
    n = np.array([b - a for a, b in spans], dtype=np.float64)
    v = np.array(values, dtype=np.float64)  # (windows, stages, 2)
    mean = np.tensordot(n / n.sum(), v, axes=1)
    return [(float(a), float(b)) for a, b in mean]


def windows(frames: int, size: int, overlap: int) -> list[tuple[int, int]]:
    """Spans ``[a, b)`` covering ``0..frames``: as few as keep each at most ``size`` frames
    with consecutive spans sharing at least ``overlap`` frames, all of one length and
    evenly spaced; a sequence of at most ``size`` frames is one span. The work is
    ``frames + (n − 1) · overlap``, linear in the length."""
    if frames <= size:
        return [(0, frames)]
    n = -(-(frames - overlap) // (size - overlap))  # ceil
    length = -(-(frames + (n - 1) * overlap) // n)
    starts = np.round(np.linspace(0, frames - length, n)).astype(int)
    return [(int(a), int(a) + length) for a in starts]


def blend_weights(spans: list[tuple[int, int]]) -> list[np.ndarray]:
    """Per-span (b − a,) weights summing to one on every frame: a linear ramp across each
    overlap (down in the earlier span, up in the later one), 1 elsewhere, so each span's
    edge frames, which see one side's temporal context only, count least."""
    raw = []
    for i, (a, b) in enumerate(spans):
        t = np.arange(a, b) + 0.5
        w = np.ones(b - a)
        if i > 0:
            w = np.minimum(w, (t - a) / (spans[i - 1][1] - a))
        if i + 1 < len(spans):
            w = np.minimum(w, (b - t) / (b - spans[i + 1][0]))
        raw.append(w)
    total = np.zeros(spans[-1][1])
    for (a, b), w in zip(spans, raw, strict=True):
        total[a:b] += w
    return [w / total[a:b] for (a, b), w in zip(spans, raw, strict=True)]


def _blend(
    parts: list[torch.Tensor], spans: list[tuple[int, int]], weights: list[np.ndarray], T: int
) -> torch.Tensor:
    """(T, ...) weighted sum of per-span tensors (b − a, ...)."""
    out = torch.zeros((T, *parts[0].shape[1:]), dtype=parts[0].dtype)
    for part, (a, b), w in zip(parts, spans, weights, strict=True):
        shape = (-1,) + (1,) * (part.dim() - 1)
        out[a:b] += torch.as_tensor(w, dtype=part.dtype).reshape(shape) * part
    return out


def _observed_sides(ev: Evidence) -> np.ndarray:
    """(2,) whether any frame has evidence of each side's arm or hand: body 2D or 3D of
    its shoulder, elbow or wrist, or its hand tracked."""
    body_w = np.asarray(ev.body_w)  # (T, 7): neck, L/R shoulder, L/R elbow, L/R wrist
    hand = np.asarray(ev.hand_w).max(axis=(0, 2), initial=0.0) + np.asarray(ev.local_w).max(
        axis=0, initial=0.0
    )
    return np.array(
        [
            body_w[:, [1 + s, 3 + s, 5 + s]].max(initial=0.0) > 0
            or ev.body_3d_w[:, [s, 2 + s, 4 + s]].max(initial=0.0) > 0
            or hand[s] > 0
            for s in range(2)
        ]
    )


def _slice_evidence(ev: Evidence, a: int, b: int) -> Evidence:
    """Frames ``a:b`` of every per-frame field (the intrinsics are shared)."""
    return Evidence(
        K=ev.K,
        body_2d=ev.body_2d[a:b],
        body_w=ev.body_w[a:b],
        hand_2d=ev.hand_2d[a:b],
        hand_w=ev.hand_w[a:b],
        local=ev.local[a:b],
        local_w=ev.local_w[a:b],
        hand_conf=ev.hand_conf[a:b],
        body_3d=ev.body_3d[a:b],
        body_3d_w=ev.body_3d_w[a:b],
    )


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


def evidence_conf(obs: Observations) -> np.ndarray:
    """(T, 2) per-frame hand confidence: the tracker's mean 2D confidence or its local-3D
    confidence, whichever is higher (0 where the hand was not seen)."""
    return evidence(obs, torch.float64).hand_conf


# -- results and model state ------------------------------------------------------------


def motion_from_landmarks(
    obs: Observations,
    landmarks: HumanLandmarks,
    cam: torch.Tensor,
    *,
    params: dict[str, np.ndarray],
    notes: tuple[str, ...],
    model_state: Mapping[str, np.ndarray] | None = None,
) -> HumanMotion:
    """A :class:`HumanMotion` from model landmarks (camera [m]) shifted by ``cam`` (T, 3)."""
    body = (landmarks.body + cam[:, None]).detach().cpu().numpy().astype(np.float64)
    hands = (landmarks.hands + cam[:, None, None]).detach().cpu().numpy().astype(np.float64)
    rows = {name: i for i, name in enumerate(BODY_LANDMARKS)}

    def pair(joint: str) -> np.ndarray:
        return np.stack([body[:, rows[f"left_{joint}"]], body[:, rows[f"right_{joint}"]]], 1)

    seen = params[HAND_CONFIDENCE] > 0
    if obs.init_hand_3d is not None:
        seen = seen | np.all(np.isfinite(obs.init_hand_3d), axis=(2, 3))
    valid = obs.valid.copy()
    if not _body_seen(obs):
        # A hand close-up: the model's arms were posed to carry the hands (so the fit
        # need not bend the fingers to make up their orientation), but they are not an
        # observation of the person's arms. No frame has a trustworthy body, so no arm
        # is retargeted: the robot's arms stay at the reference, its hands follow.
        valid[:] = False
        notes = (
            *notes,
            "no body in any frame: arms held at the reference posture, hands retargeted "
            "from the hand observations only",
        )
    return HumanMotion(
        hips=observed_hips(obs, cam.detach().cpu().numpy().astype(np.float64)),
        sequence=obs.sequence,
        fps=obs.fps,
        shoulders=pair("shoulder"),
        elbows=pair("elbow"),
        wrists=pair("wrist"),
        hands=hands,
        valid=valid,
        hand_valid=seen & obs.valid[:, None],
        neck=body[:, rows["neck"]],
        params=params,
        model_state=dict(model_state or {}),
        notes=notes,
    )


def _body_seen(obs: Observations) -> bool:
    """Some valid frame has a frame-wise 3D shoulder, elbow and wrist on both sides."""
    if obs.init_body_3d is None:
        return False
    joints = [_KP[f"{s}_{j}"] for s in ("left", "right") for j in ("shoulder", "elbow", "wrist")]
    return bool(np.any(obs.valid & np.all(np.isfinite(obs.init_body_3d[:, joints]), axis=(1, 2))))


def _store_params(
    inputs: dict[str, torch.Tensor], cam: torch.Tensor, conf: np.ndarray
) -> dict[str, np.ndarray]:
    out = {k: v.detach().cpu().numpy().astype(np.float64) for k, v in inputs.items()}
    out[CAM_INCREMENTS] = cam.detach().cpu().numpy().astype(np.float64)
    out[HAND_CONFIDENCE] = conf
    return out


def regenerate(
    model: HumanModel,
    params: Mapping[str, np.ndarray],
    state: Mapping[str, np.ndarray] | None = None,
) -> HumanLandmarks:
    """Landmarks (camera [m], camera increments applied) of a motion's stored params.

    The inverse of what :class:`Unified` stores: the model inputs and the camera
    increments added to every landmark, with the model holding the motion's constants
    ``state`` (``HumanMotion.model_state``, :meth:`HumanModel.with_state`).
    """
    if state:
        model = model.with_state(state)
    dtype = getattr(model, "dtype", torch.float64)
    inputs = {
        k: torch.as_tensor(v, dtype=dtype) for k, v in params.items() if k not in NON_MODEL_KEYS
    }
    # One thread, as in the optimisation: a long sequence's ops are big enough for torch
    # to split them over two, which is several times slower on a 2-core machine
    # (benchmarks/reconstruction.py, "Measured").
    with torch.no_grad(), _torch_threads(1):
        lm = model.forward(inputs)
    cam = torch.as_tensor(params.get(CAM_INCREMENTS, np.zeros((lm.body.shape[0], 3))), dtype=dtype)
    return HumanLandmarks(body=lm.body + cam[:, None], hands=lm.hands + cam[:, None, None])
