"""``hands=handshape``: finger features -> discrete hand states -> Viterbi -> robot presets.

The paper's distal adaptation (section V-E). Per hand and frame, finger-bending features
of the reconstructed 3D hand (:mod:`.features`) are scored against calibrated state
prototypes (:mod:`.prototypes`); a Viterbi decoder with a switching penalty and a
minimum dwell (:mod:`.viterbi`) turns the per-frame log-likelihoods into a handshape
sequence; each decoded state becomes the robot hand's calibrated preset, read from the
robot plugin (``HandSpec.preset``, substitutes included). Channels are step functions of
the decoded state: the engine's temporal conditioning (``filter=gaussian``) smooths every
command, so preset transitions follow the same Gaussian as the arms.

Signing uses the seven signing states; reach-to-grasp sequences add ``grasp``, which is
only admitted where the wrist has made most of its approach (a reach that ends in a
closing hand). ``mode=auto`` decides per sequence from the motion itself: it is a grasp
sequence when a hand decodes to a sustained grasp at the end of an approach. The grasp
onset (the first decoded grasp frame of the reaching hand) is reported; the paper
measures wrist displacement there.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from scipy.special import logsumexp

from retarget_framework.errors import ConfigError, choices
from retarget_framework.plugins import ConfigEntry
from retarget_framework.robot import RobotKinematics
from retarget_framework.stages.hand_adapter import HandAdapter
from retarget_framework.types import (
    SIDES,
    BoolArray,
    FloatArray,
    HandCommands,
    HumanMotion,
)
from retarget_plugins.hands.features import hand_features
from retarget_plugins.hands.prototypes import (
    GRASP_STATE,
    STATES,
    PrototypeClassifier,
    apply_overrides,
    calibrated_prototypes,
)
from retarget_plugins.hands.viterbi import check_decoder_options, run_lengths, viterbi_batch

MODES = ("auto", "sign", "grasp")
# Per-frame log-posterior floor [nats]: one implausible frame (a tracking glitch) costs at
# most this much, so it cannot drag the decoder into a dwell-long wrong run.
LOG_POSTERIOR_FLOOR = -40.0
MIN_SHOULDER_WIDTH_M = 0.05  # below this the shoulders are degenerate; use metres as is


@dataclass
class HandshapeConfig:
    """Schema of ``hands=handshape``.

    Attributes:
        mode: ``auto`` (decide from the motion), ``sign`` (seven signing states) or
            ``grasp`` (signing states plus ``grasp`` at the end of a reach).
        switch_penalty: Viterbi cost of a state change [nats of log-likelihood].
        min_dwell_frames: shortest decoded run of a state [frames].
        prototypes: per-state overrides, ``{state: {mean: {feature: v}, std: {feature: s}}}``
            (features in :data:`retarget_plugins.hands.features.FEATURE_NAMES`).
        approach_fraction: ``grasp`` is admitted once the wrist has covered this fraction
            of its largest displacement from the first frame.
        min_reach: smallest wrist displacement that counts as a reach [shoulder widths].
        grasp_min_frames: shortest grasp run that makes ``mode=auto`` call the sequence a
            reach-to-grasp [frames].
    """

    _target_: str = "retarget_plugins.hands.handshape.Handshape"
    mode: str = "auto"
    switch_penalty: float = 10.0
    min_dwell_frames: int = 5
    prototypes: dict[str, Any] = field(default_factory=dict)
    approach_fraction: float = 0.6
    min_reach: float = 0.5
    grasp_min_frames: int = 8


class Decoding(NamedTuple):
    raw: FloatArray  # (T, H) int state indices, per-frame classifier
    decoded: FloatArray  # (T, H) int state indices, Viterbi


class Handshape(HandAdapter):
    """Handshape recognition and robot presets; options are :class:`HandshapeConfig`'s."""

    def __init__(
        self,
        mode: str = "auto",
        switch_penalty: float = 10.0,
        min_dwell_frames: int = 5,
        prototypes: Mapping[str, Any] | None = None,
        approach_fraction: float = 0.6,
        min_reach: float = 0.5,
        grasp_min_frames: int = 8,
    ) -> None:
        if mode not in MODES:
            raise ConfigError(f"hands.mode must be one of {choices(MODES)}, got {mode!r}")
        check_decoder_options(switch_penalty, min_dwell_frames, owner="hands")
        if not 0.0 < approach_fraction <= 1.0:
            raise ConfigError(f"hands.approach_fraction must be in (0, 1], got {approach_fraction}")
        if not (np.isfinite(min_reach) and min_reach >= 0):
            raise ConfigError(f"hands.min_reach must be >= 0 shoulder widths, got {min_reach}")
        if int(grasp_min_frames) != grasp_min_frames or grasp_min_frames < 1:
            raise ConfigError(
                f"hands.grasp_min_frames must be an integer >= 1, got {grasp_min_frames}"
            )
        self.mode = mode
        self.switch_penalty = float(switch_penalty)
        self.min_dwell_frames = int(min_dwell_frames)
        self.overrides = dict(prototypes or {})
        self.approach_fraction = float(approach_fraction)
        self.min_reach = float(min_reach)
        self.grasp_min_frames = int(grasp_min_frames)
        self.classifier = PrototypeClassifier(
            apply_overrides(calibrated_prototypes(), self.overrides), STATES
        )

    # -- the pieces, public so tests and tools can inspect them ---------------------------
    def log_likelihoods(self, motion: HumanMotion) -> tuple[FloatArray, FloatArray]:
        """(T, H, S) per-frame state log-likelihoods and (T, H) feature confidences."""
        feats = hand_features(motion.hands, motion.hand_valid)
        T, H, F = feats.values.shape
        ll = self.classifier.log_likelihood(feats.values.reshape(T * H, F)).reshape(T, H, -1)
        return ll, feats.confidence

    def grasp_admissible(self, motion: HumanMotion) -> BoolArray:
        """(T, H) frames where a hand is at the end of a reach (wrist approach)."""
        shoulders = np.linalg.norm(motion.shoulders[:, 0] - motion.shoulders[:, 1], axis=-1)
        width = float(np.median(shoulders))
        width = width if width > MIN_SHOULDER_WIDTH_M else 1.0
        reach = np.linalg.norm(motion.wrists - motion.wrists[:1], axis=-1) / width  # (T, H)
        farthest = reach.max(axis=0)  # (H,)
        reaching = farthest >= self.min_reach
        progress = reach / np.maximum(farthest, 1e-12)
        return (progress >= self.approach_fraction) & reaching[None]

    def decode(self, ll: FloatArray, confidence: FloatArray, allowed: BoolArray) -> Decoding:
        """Raw and Viterbi state indices (T, H) from (T, H, S) log-likelihoods.

        ``allowed`` (T, H, S) masks states out per frame. Log-likelihoods become
        log-posteriors over the allowed states (uniform prior), floored at
        :data:`LOG_POSTERIOR_FLOOR` and weighted by the frame's confidence, so an unseen
        hand (confidence 0) scores every state alike and the decoder holds its state.
        """
        masked = np.where(allowed, ll, -np.inf)
        post = masked - logsumexp(masked, axis=-1, keepdims=True)
        score = np.where(
            allowed, confidence[..., None] * np.maximum(post, LOG_POSTERIOR_FLOOR), -np.inf
        )
        raw = np.argmax(np.where(allowed, ll, -np.inf), axis=-1)
        paths, _ = viterbi_batch(
            np.swapaxes(score, 0, 1), self.switch_penalty, self.min_dwell_frames
        )  # both hands in one pass: (H, T)
        decoded = paths.T
        return Decoding(raw=raw, decoded=decoded)

    # -- the stage ------------------------------------------------------------------------
    def adapt(self, motion: HumanMotion, robot: RobotKinematics) -> HandCommands:
        ll, confidence = self.log_likelihoods(motion)
        T, H, S = ll.shape
        grasp = STATES.index(GRASP_STATE)
        sign_only = np.ones((T, H, S), dtype=bool)
        sign_only[..., grasp] = False
        with_grasp = sign_only.copy()
        with_grasp[..., grasp] = self.grasp_admissible(motion)
        notes: list[str] = []
        if self.min_dwell_frames > T:
            notes.append(
                f"hands: min_dwell_frames={self.min_dwell_frames} is longer than the sequence "
                f"({T} frames): each hand holds one state throughout"
            )
        if self.mode == "sign":
            result, kind = self.decode(ll, confidence, sign_only), "sign"
        else:
            result = self.decode(ll, confidence, with_grasp)
            longest = [
                max(
                    (n for n, s in _runs(result.decoded[:, h]) if s == grasp),
                    default=0,
                )
                for h in range(H)
            ]
            kind = "grasp"
            if self.mode == "auto" and max(longest) < self.grasp_min_frames:
                result, kind = self.decode(ll, confidence, sign_only), "sign"
            notes.append(
                f"hands: {'reach-to-grasp' if kind == 'grasp' else 'signing'} sequence"
                + (
                    " (mode=auto, from wrist approach and hand closure)"
                    if self.mode == "auto"
                    else ""
                )
            )
        onset = _grasp_onset(result.decoded, grasp) if kind == "grasp" else None
        if kind == "grasp" and onset is None:
            notes.append("hands: mode=grasp but no hand closed into the grasp state")
        states = tuple(tuple(STATES[i] for i in result.decoded[:, h]) for h in range(H))
        raw = tuple(tuple(STATES[i] for i in result.raw[:, h]) for h in range(H))
        channels = np.empty((T, H, robot.hand_channels_per_side[0]))
        for h, spec in enumerate(robot.description.hands):
            if T and not np.any(confidence[:, h] > 0):
                # No evidence in any frame: every state scores alike and the decoder holds
                # one preset throughout; the report says which.
                notes.append(
                    f"hands: the {SIDES[h]} hand is never seen: held at the "
                    f"{states[h][0]!r} preset in every frame (0-{T - 1})"
                )
            for state in sorted(set(states[h])):
                if state in spec.substitutes:
                    notes.append(
                        f"hands: the {SIDES[h]} robot hand cannot form {state!r}; "
                        f"using its {spec.substitutes[state]!r} preset"
                    )
            presets = {s: np.asarray(spec.preset(s), dtype=np.float64) for s in set(states[h])}
            channels[:, h] = np.stack([presets[s] for s in states[h]])
        return HandCommands(
            channels=channels,
            states_raw=(raw[0], raw[1]),
            states=(states[0], states[1]),
            grasp_onset_frame=onset,
            notes=tuple(notes),
        )

    def __repr__(self) -> str:
        return (
            f"Handshape(mode={self.mode!r}, switch_penalty={self.switch_penalty}, "
            f"min_dwell_frames={self.min_dwell_frames}, "
            f"prototype_overrides={sorted(self.overrides)}, "
            f"approach_fraction={self.approach_fraction}, min_reach={self.min_reach}, "
            f"grasp_min_frames={self.grasp_min_frames})"
        )


def _runs(path: FloatArray) -> list[tuple[int, int]]:
    """(length, state) of each run of a (T,) state-index path."""
    lengths = run_lengths(path)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    return [(int(n), int(path[s])) for n, s in zip(lengths, starts, strict=True)]


def _grasp_onset(decoded: FloatArray, grasp: int) -> int | None:
    """First frame of the longest grasp run over both hands (the reaching hand's grasp)."""
    best: tuple[int, int] | None = None  # (length, start)
    for h in range(decoded.shape[1]):
        start = 0
        for n, s in _runs(decoded[:, h]):
            if s == grasp and (best is None or n > best[0]):
                best = (n, start)
            start += n
    return None if best is None else best[1]


def config_entries() -> list[ConfigEntry]:
    return [
        ConfigEntry(
            "hands",
            "handshape",
            HandshapeConfig,
            "finger features -> handshape states (Viterbi) -> calibrated robot presets",
        )
    ]
