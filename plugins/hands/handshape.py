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

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.special import logsumexp

from retarget_framework.errors import ConfigError, choices
from retarget_framework.plugins import ConfigEntry
from retarget_framework.ranges import at_least, between, greater, ranges
from retarget_framework.robot import RobotKinematics
from retarget_framework.stages.hand_adapter import HandAdapter
from retarget_framework.temporal import frame_ranges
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

log = logging.getLogger(__name__)

MODES = ("auto", "sign", "grasp")
# Per-frame log-posterior floor [nats]: one implausible frame (a tracking glitch) costs at
# most this much, so it cannot drag the decoder into a dwell-long wrong run.
LOG_POSTERIOR_FLOOR = -40.0
MIN_SHOULDER_WIDTH_M = 0.05  # below this the shoulders are degenerate; use metres as is
WRIST_SMOOTHING_FRAMES = 2.0  # σ of the wrist track the reach test reads [frames]
GRASP_ROUNDS = 4  # decodings that may each refuse late grasps
# Viterbi cost of a state change [nats]. 20, not 10: under observer.noise_px=3 the 10-nat
# decoder added a spurious 17-frame 'four' to hand_open_close.mp4 (open and four differ by
# the thumb alone); at 20 the 2 tracks of that clip and the 56 of the demo's 28 sequences
# decode alike with and without the noise (boundaries within ±1 frame), and the
# noise-free decodings are the same as at 10 (demo state accuracy 0.9929 at both).
SWITCH_PENALTY = 20.0


@ranges(
    switch_penalty=at_least(0.0, "cost of a state change [cost]"),
    min_dwell_frames=at_least(1, "a state lasts at least one frame"),
    approach_fraction=between(0.0, 1.0, "fraction of half a shoulder width"),
    min_reach=at_least(0.0, "[shoulder widths]"),
    grasp_min_frames=at_least(1, "[frames]"),
    max_path_ratio=at_least(1.0, "a path is never shorter than its chord"),
    slow_fraction=between(0.0, 1.0, "fraction of the approach speed"),
    bridge_frames=at_least(0, "[frames]; 0 = no bridging"),
    grasp_window_s=greater(0.0, "[s]"),
)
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
        max_path_ratio: a reach is a direct approach: the wrist's path from the first
            frame is at most this many times its displacement where ``grasp`` is admitted
            (a sign's back-and-forth is not a reach).
        slow_fraction: ``grasp`` is admitted where the wrist has slowed below this fraction
            of its fastest speed on the way there (the approach has decelerated).
        unseen_state: the state of a hand not seen yet, no longer seen, or unseen for more
            than ``bridge_frames``; ``None`` is the robot hand's own reference state.
        bridge_frames: unseen gaps up to this long keep the decoded state across [frames].
        grasp_window_s: a grasp must close within this long of the wrist's arrival [s].
    """

    _target_: str = "retarget_plugins.hands.handshape.Handshape"
    mode: str = "auto"
    switch_penalty: float = SWITCH_PENALTY
    min_dwell_frames: int = 5
    prototypes: dict[str, Any] = field(default_factory=dict)
    approach_fraction: float = 0.6
    min_reach: float = 0.5
    grasp_min_frames: int = 8
    max_path_ratio: float = 1.5
    slow_fraction: float = 0.35
    unseen_state: str | None = None
    bridge_frames: int = 15
    grasp_window_s: float = 1.0


class Decoding(NamedTuple):
    raw: FloatArray  # (T, H) int state indices, per-frame classifier
    decoded: FloatArray  # (T, H) int state indices, Viterbi


class Handshape(HandAdapter):
    """Handshape recognition and robot presets; options are :class:`HandshapeConfig`'s."""

    def __init__(
        self,
        mode: str = "auto",
        switch_penalty: float = SWITCH_PENALTY,
        min_dwell_frames: int = 5,
        prototypes: Mapping[str, Any] | None = None,
        approach_fraction: float = 0.6,
        min_reach: float = 0.5,
        grasp_min_frames: int = 8,
        max_path_ratio: float = 1.5,
        slow_fraction: float = 0.35,
        unseen_state: str | None = None,
        bridge_frames: int = 15,
        grasp_window_s: float = 1.0,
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
        if not (np.isfinite(max_path_ratio) and max_path_ratio >= 1.0):
            raise ConfigError(f"hands.max_path_ratio must be a number >= 1, got {max_path_ratio}")
        if not 0.0 < slow_fraction <= 1.0:
            raise ConfigError(f"hands.slow_fraction must be in (0, 1], got {slow_fraction}")
        if unseen_state is not None and unseen_state not in STATES:
            raise ConfigError(
                f"hands.unseen_state={unseen_state!r} is not a state; valid: {choices(STATES)} "
                "or null (the robot hand's reference state)"
            )
        if int(bridge_frames) != bridge_frames or bridge_frames < 0:
            raise ConfigError(f"hands.bridge_frames must be an integer >= 0, got {bridge_frames}")
        if not (np.isfinite(grasp_window_s) and grasp_window_s > 0):
            raise ConfigError(f"hands.grasp_window_s must be > 0 seconds, got {grasp_window_s}")
        self.grasp_window_s = float(grasp_window_s)
        self.max_path_ratio = float(max_path_ratio)
        self.slow_fraction = float(slow_fraction)
        self.unseen_state = unseen_state
        self.bridge_frames = int(bridge_frames)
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
        """(T, H) frames where a hand is at the end of a reach to grasp: the wrist (relative
        to its shoulder) has made most of its largest displacement from the first frame
        (``approach_fraction`` of it, at least ``min_reach`` shoulder widths), along a
        direct path (at most ``max_path_ratio`` times the straight distance from where
        the approach started, the last frame nearest the first position) and has slowed
        down on arrival (below ``slow_fraction`` of its fastest speed so far). A sign's
        transient approach passes through such a place at speed, or gets there along a
        winding path."""
        shoulders = np.linalg.norm(motion.shoulders[:, 0] - motion.shoulders[:, 1], axis=-1)
        width = float(np.median(shoulders))
        width = width if width > MIN_SHOULDER_WIDTH_M else 1.0
        # Relative to the same-side shoulder (a lean or a step moves the wrist, not the
        # reach), in shoulder widths, smoothed over a few frames: keypoint jitter adds path
        # length and speed, not reach.
        wrists = gaussian_filter1d(
            (motion.wrists - motion.shoulders) / width, WRIST_SMOOTHING_FRAMES, axis=0
        )
        reach = np.linalg.norm(wrists - wrists[:1], axis=-1)  # (T, H)
        farthest = reach.max(axis=0)  # (H,)
        reaching = farthest >= self.min_reach
        progress = reach / np.maximum(farthest, 1e-12)
        step = np.zeros_like(reach)
        step[1:] = np.linalg.norm(np.diff(wrists, axis=0), axis=-1)
        path = np.cumsum(step, axis=0)
        # The approach starts where the wrist was last nearest its first position; it is
        # direct when, on arriving (progress first reaching approach_fraction), the path
        # travelled since is at most max_path_ratio times the straight distance. The
        # arrival's verdict holds while the wrist stays there (its jitter during a hold
        # adds path, not approach).
        arrived = progress >= self.approach_fraction
        direct = np.zeros(reach.shape, dtype=bool)
        for h in range(reach.shape[1]):
            start, verdict = 0, False
            for t in range(reach.shape[0]):
                if reach[t, h] <= reach[start, h]:
                    start = t
                if arrived[t, h] and (t == 0 or not arrived[t - 1, h]):
                    straight = float(np.linalg.norm(wrists[t, h] - wrists[start, h]))
                    travelled = float(path[t, h] - path[start, h])
                    verdict = travelled <= self.max_path_ratio * max(straight, 1e-12)
                direct[t, h] = verdict and bool(arrived[t, h])
        slowed = step <= self.slow_fraction * np.maximum.accumulate(step, axis=0)
        return (progress >= self.approach_fraction) & reaching[None] & direct & slowed

    def decode_grasp(
        self, ll: FloatArray, confidence: FloatArray, allowed: BoolArray, fps: float
    ) -> Decoding:
        """:meth:`decode` with ``grasp`` where ``allowed``, and a grasp that closes only
        once the wrist has long arrived (more than ``grasp_window_s`` after its approach
        ended) refused: a reach closes on its object as it arrives; a hand that signs at
        a place for seconds and then curls its fingers is signing. A refused grasp's
        place is decoded again without it (at most a few rounds: each removes a run)."""
        grasp = STATES.index(GRASP_STATE)
        allowed = allowed.copy()
        window = max(1, round(self.grasp_window_s * fps))
        result = self.decode(ll, confidence, allowed)
        for _ in range(GRASP_ROUNDS):
            refused = False
            for h in range(allowed.shape[1]):
                place = allowed[:, h, grasp]
                for start, length in _true_runs(result.decoded[:, h] == grasp):
                    arrival = start
                    while arrival > 0 and place[arrival - 1]:
                        arrival -= 1
                    if start - arrival > window:
                        end = start + length
                        while end < place.shape[0] and place[end]:
                            end += 1
                        allowed[start:end, h, grasp] = False
                        refused = True
            if not refused:
                break
            result = self.decode(ll, confidence, allowed)
        return result

    def _hold_state(self, reference_state: str) -> str:
        """The unseen state: the option, else the robot hand's reference state (``open``
        when that is not one of the decoder's states)."""
        if self.unseen_state is not None:
            return self.unseen_state
        return reference_state if reference_state in STATES else "open"

    def unseen(self, confidence: FloatArray) -> BoolArray:
        """(T, H) frames whose hand holds the unseen state: before it is first seen, after
        it is last seen, and in unseen gaps longer than ``bridge_frames``."""
        seen = confidence > 0
        out = ~seen
        for h in range(seen.shape[1]):
            t = 0
            for length, is_seen in _bool_runs(seen[:, h]):
                interior = t > 0 and t + length < seen.shape[0]
                if not is_seen and interior and length <= self.bridge_frames:
                    out[t : t + length, h] = False
                t += length
        return out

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
        # A hand not seen (yet, any more, or for long) holds the unseen state, never a
        # state decoded from nothing.
        unseen = self.unseen(confidence)
        for h, spec in enumerate(robot.description.hands):
            hold = STATES.index(self._hold_state(spec.reference_state))
            for allowed in (sign_only, with_grasp):
                allowed[unseen[:, h], h, :] = False
                allowed[unseen[:, h], h, hold] = True
        notes: list[str] = []
        if self.min_dwell_frames > T:
            degenerate = (
                f"hands: min_dwell_frames={self.min_dwell_frames} is longer than the sequence "
                f"({T} frames): each hand holds one state throughout"
            )
            notes.append(degenerate)
            log.warning("%s", degenerate)  # a setting that defeats the decoder: say it now
        if self.mode == "sign":
            result, kind = self.decode(ll, confidence, sign_only), "sign"
        else:
            result = self.decode_grasp(ll, confidence, with_grasp, motion.fps)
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
                notes.append(
                    f"hands: the {SIDES[h]} hand is never seen: held at the "
                    f"{states[h][0]!r} preset in every frame (0-{T - 1})"
                )
            elif unseen[:, h].any():
                hold_state = self._hold_state(spec.reference_state)
                notes.append(
                    f"hands: the {SIDES[h]} hand is unseen in frames "
                    f"{frame_ranges(unseen[:, h])} (before it is seen, after, or for more "
                    f"than {self.bridge_frames} frames): held at {hold_state!r} there"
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
            f"grasp_min_frames={self.grasp_min_frames}, max_path_ratio={self.max_path_ratio}, "
            f"slow_fraction={self.slow_fraction}, unseen_state={self.unseen_state!r}, "
            f"bridge_frames={self.bridge_frames}, grasp_window_s={self.grasp_window_s})"
        )


def _true_runs(mask: BoolArray) -> list[tuple[int, int]]:
    """(start, length) of the runs of True in a (T,) mask."""
    out, t = [], 0
    for length, value in _bool_runs(mask):
        if value:
            out.append((t, length))
        t += length
    return out


def _bool_runs(mask: BoolArray) -> list[tuple[int, bool]]:
    """(length, value) of the runs of a (T,) boolean mask, in order."""
    out: list[tuple[int, bool]] = []
    for value in mask.tolist():
        if out and out[-1][1] == value:
            out[-1] = (out[-1][0] + 1, value)
        else:
            out.append((1, value))
    return out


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
