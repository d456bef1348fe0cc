"""Hand repairers: ``roundtrip`` (the paper's model-space repair, section IV-A) and ``none``.

Round-trip outliers are found by :func:`detect`
(:func:`~retarget_framework.temporal.roundtrip_outliers`: departure from both neighbours
while they agree, motion reversal, hand confidence, finite-depth validity). The
``roundtrip`` metric family counts them before and after the repair, whichever repairer
ran (``reconstruction.roundtrip_outliers_before/after``); the repairer reports what it
did (``repair.interpolated_hand_frames``).

``roundtrip`` replaces each detected frame's hand-pose block — the hand's 54-dim block
and the arm parameters that orient the hand on the arm (upper-arm and forearm twist and
the two wrist angles: the rig and MHR keep the wrist in the body pose) — by linear
interpolation between the trusted frames around it, in parameter space, and regenerates
the landmarks through the human model, so the repaired hand stays an articulated hand
on its own arm. A motion without model parameters (``framewise``, ``late_fusion``) is
repaired the same way in wrist-local landmark space (noted in the report).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from omegaconf import MISSING

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.plugins import ConfigEntry
from retarget_framework.ranges import Range, at_least, between, greater, ranges
from retarget_framework.stages.human_model import BODY_LANDMARKS, HumanModel
from retarget_framework.stages.repairer import Repairer, RepairResult
from retarget_framework.temporal import (
    LOW_CONFIDENCE,
    LOW_CONFIDENCE_JUMP_FACTOR,
    ROUNDTRIP_AGREE,
    ROUNDTRIP_JUMP,
    ROUNDTRIP_MAX_SPAN,
    ROUNDTRIP_REVERSAL_COS,
    roundtrip_outliers,
)
from retarget_framework.types import BoolArray, FloatArray, HumanMotion
from retarget_plugins.reconstruction.configs import HAND_CONFIDENCE

# Arm parameters (indices into a side's 10 MHR-named arm DoFs) interpolated with the hand
# block: the rotations that orient the hand on the arm without moving the elbow —
# uparm_twist (about the upper arm: with a nearly straight elbow a wrong hand
# orientation is explained by it), lowarm_twist, wrist_ry, wrist_rz.
DISTAL_ARM_DOFS: tuple[int, ...] = (3, 7, 8, 9)


def motion_confidence(motion: HumanMotion) -> FloatArray:
    """(T, H) hand confidence: the reconstructor's ``params["hand_confidence"]``, else
    ``hand_valid`` as 1/0."""
    conf = motion.params.get(HAND_CONFIDENCE)
    if conf is not None and np.shape(conf) == motion.hand_valid.shape:
        return np.asarray(conf, dtype=np.float64)
    return motion.hand_valid.astype(np.float64)


@ranges(
    jump=greater(0.0, "[shoulder widths per frame]"),
    agree=Range(0.0, 1.0, low_open=True, reason="a fraction"),
    reversal_cos=between(-1.0, 1.0, "a cosine"),
    low_confidence=between(0.0, 1.0, "a confidence"),
    low_confidence_factor=between(0.0, 1.0, "a factor on the thresholds"),
    max_span=at_least(1, "[frames]"),
)
@dataclass
class DetectorConfig:
    """Round-trip detector thresholds (:func:`retarget_framework.temporal.roundtrip_outliers`).

    Attributes:
        jump: departure from both neighbours [palm scales of the normalised local hand].
        agree: neighbours' distance below this fraction of the departure.
        reversal_cos: the steps into and out of the span must have a cosine below this.
        low_confidence: hand confidence below which ``jump`` is scaled by
            ``low_confidence_factor``.
        low_confidence_factor: see ``low_confidence``.
        max_span: longest departure [frames].
    """

    jump: float = ROUNDTRIP_JUMP
    agree: float = ROUNDTRIP_AGREE
    reversal_cos: float = ROUNDTRIP_REVERSAL_COS
    low_confidence: float = LOW_CONFIDENCE
    low_confidence_factor: float = LOW_CONFIDENCE_JUMP_FACTOR
    max_span: int = ROUNDTRIP_MAX_SPAN


def detector_config(options: Any, option: str = "repair.detector") -> DetectorConfig:
    """The detector thresholds of a config node (None: the defaults), checked; errors name
    ``option``."""
    if options is None:
        return DetectorConfig()
    if isinstance(options, DetectorConfig):
        return options
    valid = {f.name for f in dataclasses.fields(DetectorConfig)}
    unknown = set(options) - valid
    if unknown:
        raise ConfigError(f"{option} has unknown keys {sorted(unknown)}; valid: {sorted(valid)}")
    d = DetectorConfig(**options)
    if d.jump <= 0 or not 0 < d.agree <= 1 or d.max_span < 1 or not -1 <= d.reversal_cos <= 1:
        raise ConfigError(
            f"{option} needs jump > 0, 0 < agree <= 1, -1 <= reversal_cos <= 1 and "
            f"max_span >= 1; got {d}"
        )
    return d


DETECT_BLOCK_FRAMES = 1024  # a longer motion is detected in blocks of this many frames


def detect(
    motion: HumanMotion, detector: DetectorConfig | None = None, frames: slice = slice(None)
) -> BoolArray:
    """(T, H) round-trip outliers of a motion (its confidence from :func:`motion_confidence`),
    or of the frames ``frames`` of it taken as a sequence of their own.

    More than :data:`DETECT_BLOCK_FRAMES` frames are detected block by block, each with
    :func:`dependence_radius` frames of context on either side: the whole-sequence result
    exactly, with temporaries of a fixed size that stay in the CPU caches, where one pass
    over a long sequence's landmarks would not (the scaling workload of
    ``benchmarks/run.py``, "Measured").
    """
    d = detector or DetectorConfig()
    hands, conf = motion.hands[frames], motion_confidence(motion)[frames]
    T = hands.shape[0]
    r = dependence_radius(d.max_span)
    if DETECT_BLOCK_FRAMES + 2 * r >= T:
        return _detect(hands, conf, d)
    out = np.empty(hands.shape[:2], dtype=bool)
    for start in range(0, T, DETECT_BLOCK_FRAMES):
        stop = min(T, start + DETECT_BLOCK_FRAMES)
        a, b = max(0, start - r), min(T, stop + r)
        out[start:stop] = _detect(hands[a:b], conf[a:b], d)[start - a : stop - a]
    return out


def _detect(hands: FloatArray, conf: FloatArray, d: DetectorConfig) -> BoolArray:
    return roundtrip_outliers(
        hands,
        conf,
        jump=d.jump,
        agree=d.agree,
        reversal_cos=d.reversal_cos,
        low_confidence=d.low_confidence,
        low_confidence_factor=d.low_confidence_factor,
        max_span=d.max_span,
    )


def dependence_radius(max_span: int) -> int:
    """Frames on either side that one frame's detection depends on: a span of s frames
    reads anchors up to s frames away, whose own status came from the spans shorter than
    s, so the radius is 1 + 2 + … + max_span."""
    return max_span * (max_span + 1) // 2


@dataclass
class NoRepairConfig:
    _target_: str = "retarget_plugins.repair.roundtrip.NoRepair"


class NoRepair(Repairer):
    """Passes the motion through (the ``roundtrip`` metric still counts its outliers)."""

    def repair(self, motion: HumanMotion) -> RepairResult:
        return RepairResult(motion)


@dataclass
class RoundTripConfig:
    """``repair=roundtrip``: model-space repair of transient hand departures.

    Attributes:
        human: the human model regenerating the landmarks (``${human}``; must be the
            reconstruction's model).
        detector: round-trip detector thresholds.
        distal_arm_dofs: per-side arm parameters interpolated with the hand block.
    """

    _target_: str = "retarget_plugins.repair.roundtrip.RoundTrip"
    human: Any = MISSING  # conf/<group>/<name>.yaml sets ${human}
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    distal_arm_dofs: list[int] = field(default_factory=lambda: list(DISTAL_ARM_DOFS))


def interpolation_anchors(flagged: BoolArray) -> tuple[np.ndarray, np.ndarray, FloatArray]:
    """For (T,) flags: per frame the trusted frames before/after and the blend weight.

    Frames before the first (after the last) trusted frame hold it. Unflagged frames are
    their own anchors with weight 0.
    """
    T = flagged.shape[0]
    idx = np.arange(T)
    trusted = np.flatnonzero(~flagged)
    if trusted.size == 0:
        raise InputError("every frame of a hand is a round-trip outlier: nothing to anchor on")
    n = trusted.size
    first_after = np.searchsorted(trusted, idx, side="left")  # first trusted >= t
    last_before = np.searchsorted(trusted, idx, side="right") - 1  # last trusted <= t
    after = trusted[np.minimum(first_after, n - 1)]
    before = trusted[np.maximum(last_before, 0)]
    after = np.where(first_after >= n, before, after)
    before = np.where(last_before < 0, after, before)
    span = after - before
    weight = np.where(span > 0, (idx - before) / np.maximum(span, 1), 0.0)
    return before, after, weight


class RoundTrip(Repairer):
    """Detect round-trip hand outliers and re-interpolate them in parameter space."""

    def __init__(
        self,
        human: HumanModel,
        detector: Any = None,
        distal_arm_dofs: list[int] | tuple[int, ...] = DISTAL_ARM_DOFS,
    ) -> None:
        if not isinstance(human, HumanModel):
            raise ConfigError(
                f"repair.human must be a human model (human=rig or human=mhr), got "
                f"{type(human).__name__}"
            )
        self.human = human
        self.detector = detector_config(detector)
        self.distal_arm_dofs = tuple(int(i) for i in distal_arm_dofs)

    def repair(self, motion: HumanMotion) -> RepairResult:
        flagged = detect(motion, self.detector)
        stats: dict[str, float | int] = {INTERPOLATED: int(flagged.sum())}
        if not flagged.any():
            return RepairResult(motion, stats)
        if "hands" in motion.params and "arms" in motion.params:
            repaired = self._in_parameter_space(motion, flagged)
        else:
            repaired = self._in_landmark_space(motion, flagged)
        return RepairResult(repaired, stats)

    def _in_parameter_space(self, motion: HumanMotion, flagged: BoolArray) -> HumanMotion:
        # Only the two blocks that change are copied; the rest is shared with the input.
        params = dict(motion.params)
        params["hands"] = np.array(params["hands"], copy=True)
        params["arms"] = np.array(params["arms"], copy=True)
        T = motion.frames
        hands = params["hands"].reshape(T, 2, -1)
        arms = params["arms"].reshape(T, 2, -1)
        distal = list(self.distal_arm_dofs)
        if distal and max(distal) >= arms.shape[-1]:
            raise ConfigError(
                f"repair.distal_arm_dofs {distal} exceed the model's {arms.shape[-1]} arm "
                "parameters per side"
            )
        for side in range(2):
            if not flagged[:, side].any():
                continue
            a, b, w = interpolation_anchors(flagged[:, side])
            sel = flagged[:, side]
            blend = w[sel, None]
            hands[sel, side] = (1 - blend) * hands[a[sel], side] + blend * hands[b[sel], side]
            for k in distal:
                arms[sel, side, k] = (1 - w[sel]) * arms[a[sel], side, k] + w[sel] * arms[
                    b[sel], side, k
                ]
        params["hands"] = hands.reshape(motion.params["hands"].shape)
        params["arms"] = arms.reshape(motion.params["arms"].shape)
        # Every param is per frame: only the repaired frames are regenerated, so
        # the cost grows with what was repaired, not with the sequence.
        frames = np.flatnonzero(flagged.any(axis=1))
        # Imported here, not at the top: it runs the (torch) human model, and this module
        # is imported whenever plugins register, before any input is read.
        from retarget_plugins.reconstruction.unified.results import regenerate

        landmarks = regenerate(
            self.human, {k: v[frames] for k, v in params.items()}, motion.model_state
        )
        new_hands = landmarks.hands.detach().cpu().numpy().astype(np.float64)
        body = landmarks.body.detach().cpu().numpy().astype(np.float64)
        rows = {name: i for i, name in enumerate(BODY_LANDMARKS)}
        sel = flagged[frames]

        def replaced(old: FloatArray, new: FloatArray) -> FloatArray:
            out = old.copy()
            mask = sel.reshape(sel.shape + (1,) * (old.ndim - 2))
            out[frames] = np.where(mask, new, old[frames])
            return out

        def joints(name: str, old: FloatArray) -> FloatArray:
            return replaced(old, body[:, [rows[f"left_{name}"], rows[f"right_{name}"]]])

        return dataclasses.replace(
            motion,
            elbows=joints("elbow", motion.elbows),
            wrists=joints("wrist", motion.wrists),
            hands=replaced(motion.hands, new_hands),
            hand_valid=motion.hand_valid | flagged,
            params=params,
            notes=(*motion.notes, _note(flagged, "parameter space")),
        )

    @staticmethod
    def _in_landmark_space(motion: HumanMotion, flagged: BoolArray) -> HumanMotion:
        local = motion.hands - motion.wrists[:, :, None]
        out = motion.hands.copy()
        for side in range(2):
            if not flagged[:, side].any():
                continue
            a, b, w = interpolation_anchors(flagged[:, side])
            sel = flagged[:, side]
            blend = w[sel, None, None]
            interp = (1 - blend) * local[a[sel], side] + blend * local[b[sel], side]
            out[sel, side] = motion.wrists[sel, side, None] + interp
        return dataclasses.replace(
            motion,
            hands=out,
            hand_valid=motion.hand_valid | flagged,
            notes=(
                *motion.notes,
                _note(flagged, "wrist-local landmark space (the motion has no model parameters)"),
            ),
        )

    def __repr__(self) -> str:
        return f"RoundTrip(human={self.human!r}, detector={self.detector})"


OUTLIERS_BEFORE = "reconstruction.roundtrip_outliers_before"  # in the reconstruction
OUTLIERS_AFTER = "reconstruction.roundtrip_outliers_after"  # in the motion the robot follows
INTERPOLATED = "repair.interpolated_hand_frames"  # the repair's own statistic


def _note(flagged: BoolArray, where: str) -> str:
    return (
        f"roundtrip repair: {int(flagged[:, 0].sum())} left and {int(flagged[:, 1].sum())} "
        f"right hand frames re-interpolated in {where}"
    )


def config_entries() -> list[ConfigEntry]:
    return [
        ConfigEntry("repair", "none", NoRepairConfig, "no hand repair"),
        ConfigEntry(
            "repair",
            "roundtrip",
            RoundTripConfig,
            "model-space repair of round-trip hand outliers (section IV-A)",
        ),
    ]
