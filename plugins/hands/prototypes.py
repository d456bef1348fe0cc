"""Handshape prototypes: per-state feature means and covariances, and the classifier.

A prototype is calibrated, not hand-tuned: each state has a canonical finger pose
(:data:`CANONICAL_POSES`, joint angles of an articulated hand), which is perturbed with
seeded Gaussian noise on every finger DoF and on the hand's proportions, turned into
21 landmarks by a hand model's forward kinematics, and reduced to features
(:mod:`.features`); the state's prototype is the mean and covariance of those features.
The calibration runs once per process (:func:`calibrated_prototypes` is cached) and is
deterministic for its seed, so every run and test sees the same table.

The default table is calibrated on the pipeline's own human model, the ``rig``
(:data:`RIG_CANONICAL_POSES` in its 27 MHR-named finger DoFs, landmarks from
:meth:`RigHumanModel.hand_points` with perturbed phalanx lengths and hand size), so the
prototypes describe the hands the reconstruction produces. :func:`finger_angle_hand`, an
explicit finger-angle hand written against the 21-landmark OpenPose layout, is a second,
independent hand model (:data:`CANONICAL_POSES`); any forward with the same signature
(``(N, D) angles, rng -> (N, 21, 3) landmarks``) can be passed to :func:`calibrate`.

The classifier (:class:`PrototypeClassifier`) is a Gaussian per state: per-frame state
log-likelihoods that the temporal decoder (:mod:`.viterbi`) turns into a state sequence.
Users override any state's mean or spread per feature from the config
(:func:`apply_overrides`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from retarget_framework.errors import ConfigError, choices
from retarget_framework.geometry import unit
from retarget_framework.types import (
    HAND_INDEX,
    HAND_LITTLE,
    HAND_MIDDLE,
    HAND_RING,
    HAND_THUMB,
    N_HAND_LANDMARKS,
    FloatArray,
)
from retarget_plugins.hands.features import FEATURE_NAMES, N_FEATURES, hand_features

# The paper's vocabulary: seven signing handshapes plus the reach-to-grasp configuration.
SIGN_STATES: tuple[str, ...] = ("open", "fist", "one", "two", "three", "four", "thumb")
GRASP_STATE = "grasp"
STATES: tuple[str, ...] = (*SIGN_STATES, GRASP_STATE)

CALIBRATION_SEED = 20240611
CALIBRATION_SAMPLES = 400  # hands per state
DOF_NOISE_RAD = np.deg2rad(7.0)  # std of every finger DoF around the canonical pose
SCALE_NOISE = 0.12  # std of the overall hand scale (relative)
BONE_NOISE = 0.06  # std of each phalanx length (relative)
# Observation noise on every landmark [m] (a reconstructed hand is never exact; noise
# biases the flexion of straight fingers upward, and the prototypes must know it).
LANDMARK_NOISE_M = 0.002
# Per-feature floor on the prototype std [rad or ratio]: the demo's and a tracker's hands
# come from other hand models than the calibration hand; no prototype may be sharper
# than the disagreement between hand models.
STD_FLOOR = 0.12
# The thumb features depend most on the hand model's thumb (its CMC placement and how
# opposition is parameterised), so their floors are wider.
STD_FLOOR_FEATURE: Mapping[str, float] = {
    "thumb_opposition": 0.2,
    "thumb_index_gap": 0.2,
    "finger_spread": 0.1,
}

# -- the calibration hand ---------------------------------------------------------------
FINGER_DOFS: tuple[str, ...] = ("splay", "mcp", "pip", "dip")
THUMB_DOFS: tuple[str, ...] = ("abduction", "opposition", "mcp", "ip")
DOF_NAMES: tuple[str, ...] = (
    *(f"{f}_{d}" for f in ("index", "middle", "ring", "little") for d in FINGER_DOFS),
    *(f"thumb_{d}" for d in THUMB_DOFS),
)
N_DOF = len(DOF_NAMES)

# Right hand frame: x distal (wrist -> middle MCP), y ulnar (index -> little), z palmar [m].
_MCP = np.array(
    [[0.090, -0.025, 0.004], [0.093, -0.002, 0.0], [0.087, 0.018, 0.003], [0.078, 0.035, 0.008]]
)
_PHALANGES = np.array(
    [[0.043, 0.025, 0.018], [0.047, 0.029, 0.019], [0.044, 0.027, 0.019], [0.035, 0.020, 0.017]]
)
_THUMB_CMC = np.array([0.026, -0.022, 0.012])
_THUMB_BONES = np.array([0.044, 0.031, 0.027])  # metacarpal, proximal, distal [m]
_FINGER_IDS = (HAND_INDEX, HAND_MIDDLE, HAND_RING, HAND_LITTLE)


def _rodrigues(v: FloatArray, axis: FloatArray, angle: FloatArray) -> FloatArray:
    """Rotate (N, 3) vectors about (N, 3) unit axes by (N,) angles [rad]."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return v * c + np.cross(axis, v) * s + axis * np.sum(axis * v, -1, keepdims=True) * (1 - c)


def finger_angle_hand(
    angles: FloatArray, scale: FloatArray | None = None, bone_scale: FloatArray | None = None
) -> FloatArray:
    """Right-hand landmarks (N, 21, 3) [m] from (N, N_DOF) finger angles [rad].

    Fingers: ``splay`` turns the finger toward the little finger in the palm plane, then
    MCP, PIP and DIP flex it toward the palm. Thumb: the metacarpal leaves the CMC at
    ``abduction`` from the distal axis toward the radial side and is raised by
    ``opposition`` out of the palm plane (palmar); MCP and IP then bend it in the plane
    that holds the metacarpal and a mostly ulnar, partly palmar direction (the thumb
    folds across the palm, not away from it).

    Args:
        angles: (N, N_DOF) in :data:`DOF_NAMES` order.
        scale: (N,) overall size factor (default 1).
        bone_scale: (N, 19) factors on the 16 finger phalanges and 3 thumb bones.
    """
    angles = np.atleast_2d(np.asarray(angles, dtype=np.float64))
    N = angles.shape[0]
    scale = np.ones(N) if scale is None else np.asarray(scale, dtype=np.float64)
    bones = np.ones((N, 19)) if bone_scale is None else np.asarray(bone_scale, dtype=np.float64)
    out = np.zeros((N, N_HAND_LANDMARKS, 3))
    ex, ey, ez = np.eye(3)
    for f, ids in enumerate(_FINGER_IDS):
        splay, mcp, pip, dip = (angles[:, 4 * f + j] for j in range(4))
        point = np.broadcast_to(_MCP[f], (N, 3)).copy()
        out[:, ids[0]] = point
        direction = np.broadcast_to(ex, (N, 3)).copy()
        direction = _rodrigues(direction, np.broadcast_to(ez, (N, 3)), splay)
        axis = unit(np.cross(direction, ez))  # flexion turns the finger toward +z (palmar)
        cumulative = np.zeros(N)
        for k, flex in enumerate((mcp, pip, dip)):
            cumulative = cumulative + flex
            d = _rodrigues(direction, axis, cumulative)
            point = point + _PHALANGES[f, k] * bones[:, 4 * f + k, None] * d
            out[:, ids[k + 1]] = point
    abd, opp, t_mcp, t_ip = (angles[:, 16 + j] for j in range(4))
    e1 = np.stack([np.cos(opp) * np.cos(abd), -np.cos(opp) * np.sin(abd), np.sin(opp)], axis=-1)
    toward_palm = unit(np.broadcast_to(ey + 0.5 * ez, (N, 3)))
    e2 = unit(toward_palm - np.sum(toward_palm * e1, -1, keepdims=True) * e1)
    point = np.broadcast_to(_THUMB_CMC, (N, 3)).copy()
    out[:, HAND_THUMB[0]] = point
    cumulative = np.zeros(N)
    for k, flex in enumerate((np.zeros(N), t_mcp, t_ip)):
        cumulative = cumulative + flex
        d = np.cos(cumulative)[:, None] * e1 + np.sin(cumulative)[:, None] * e2
        point = point + _THUMB_BONES[k] * bones[:, 16 + k, None] * d
        out[:, HAND_THUMB[k + 1]] = point
    return out * scale[:, None, None]


def _pose(
    extended: tuple[bool, bool, bool, bool],
    thumb: tuple[float, float, float, float],
    *,
    spread_deg: float = 4.0,
    curl: tuple[float, float, float] = (85.0, 100.0, 60.0),
) -> FloatArray:
    """Canonical pose [rad] from which fingers are extended and the thumb's angles [deg]."""
    values = []
    for f, up in enumerate(extended):
        splay = (f - 1.2) * spread_deg
        values += [splay, *((0.0, 0.0, 0.0) if up else curl)]
    return np.deg2rad(np.array([*values, *thumb], dtype=np.float64))


_THUMB_WRAPPED = (15.0, 45.0, 45.0, 35.0)  # over the curled middle phalanges
CANONICAL_POSES: dict[str, FloatArray] = {
    "open": _pose((True, True, True, True), (45.0, 15.0, 5.0, 5.0), spread_deg=5.0),
    "fist": _pose((False, False, False, False), _THUMB_WRAPPED, spread_deg=1.0),
    "one": _pose((True, False, False, False), _THUMB_WRAPPED, spread_deg=1.0),
    "two": _pose((True, True, False, False), _THUMB_WRAPPED, spread_deg=6.0),
    # Index, middle and ring extended (the demo's and the counting "three"); a robot
    # preset may realise it differently, the features describe the human hand.
    "three": _pose((True, True, True, False), _THUMB_WRAPPED, spread_deg=6.0),
    # Thumb folded across the palm, its tip near the ring finger's base.
    "four": _pose((True, True, True, True), (0.0, 30.0, 45.0, 45.0), spread_deg=6.0),
    "thumb": _pose((False, False, False, False), (60.0, 0.0, 0.0, 0.0), spread_deg=1.0),
    # Power grasp around a ~6 cm object: fingers half closed, thumb opposed.
    "grasp": _pose(
        (False, False, False, False), (45.0, 65.0, 15.0, 15.0), spread_deg=2.0, curl=(45, 55, 25)
    ),
}

HandForward = Callable[[FloatArray, np.random.Generator], FloatArray]


def _finger_angle_forward(angles: FloatArray, rng: np.random.Generator) -> FloatArray:
    N = angles.shape[0]
    scale = 1.0 + SCALE_NOISE * rng.standard_normal(N)
    bones = 1.0 + BONE_NOISE * rng.standard_normal((N, 19))
    hands = finger_angle_hand(angles, np.clip(scale, 0.6, 1.5), np.clip(bones, 0.7, 1.3))
    return hands + LANDMARK_NOISE_M * rng.standard_normal(hands.shape)


# -- the rig's canonical poses ---------------------------------------------------------
# The rig's 27 finger DoFs (MHR order: pinky, ring, middle, index, each MCP (rx, ry, rz),
# PIP rz, DIP rz; thumb0 (ry, rz), thumb1 (rx, ry, rz), thumb2 rz, thumb3 rz). Signs: rz > 0
# flexes, a long finger's ry > 0 deviates it radially (toward the thumb), thumb1 rz > 0
# swings the thumb across the palm. Values [deg] were fitted once to the finger-angle
# hand's canonical landmarks (:data:`CANONICAL_POSES`, palm-scale normalised; the wrapped
# and the "thumb" thumbs to that hand's thumb features, where a landmark fit of the
# differently built rig thumb lands in a poor local minimum), the finger twists then set
# to zero, and rounded.
RIG_FINGERS = ("little", "ring", "middle", "index")  # MHR's order of the long fingers
_RIG_EXTENDED = {"little": (0, -5, 7, -8, 0), "ring": (0, -3, 2, -3, 1),
                 "middle": (0, 2, 0, 0, 0), "index": (0, 6, 0, 0, 0)}  # fmt: skip
_RIG_CURLED = {"little": (0, 4, 85, 85, 75), "ring": (0, 2, 85, 96, 65),
               "middle": (0, 2, 85, 99, 61), "index": (0, 1, 83, 98, 63)}  # fmt: skip
_RIG_GRASP = {"little": (0, 2, 51, 39, 36), "ring": (0, 1, 45, 55, 26),
              "middle": (0, 2, 44, 56, 26), "index": (0, 3, 45, 50, 28)}  # fmt: skip
# One wrapped thumb for fist, one, two and three, as in CANONICAL_POSES.
_RIG_THUMB_WRAPPED = (0, -1, 26, -13, 30, 44, 37)  # over the curled middle phalanges
_RIG_THUMBS = {
    "open": (-1, 1, 25, 2, -12, 6, 6),
    "fist": _RIG_THUMB_WRAPPED,
    "one": _RIG_THUMB_WRAPPED,
    "two": _RIG_THUMB_WRAPPED,
    "three": _RIG_THUMB_WRAPPED,
    "four": (1, 0, 23, -26, 22, 50, 48),
    "thumb": (25, -25, -40, 6, 32, -20, -5),  # abducted and extended, at the rig's limits
    "grasp": (-5, 25, 7, 10, -15, 55, 2),
}
_RIG_EXTENDED_FINGERS = {
    "open": ("little", "ring", "middle", "index"),
    "fist": (),
    "one": ("index",),
    "two": ("index", "middle"),
    "three": ("index", "middle", "ring"),
    "four": ("little", "ring", "middle", "index"),
    "thumb": (),
}


def _rig_pose(state: str) -> FloatArray:
    fingers: list[float] = []
    for finger in RIG_FINGERS:
        if state == GRASP_STATE:
            fingers += _RIG_GRASP[finger]
        elif finger in _RIG_EXTENDED_FINGERS[state]:
            fingers += _RIG_EXTENDED[finger]
        else:
            fingers += _RIG_CURLED[finger]
    return np.deg2rad(np.array([*fingers, *_RIG_THUMBS[state]], dtype=np.float64))


RIG_CANONICAL_POSES: dict[str, FloatArray] = {state: _rig_pose(state) for state in STATES}
RIG_SHAPE_VARIANTS = 16  # perturbed rig hands the calibration samples are spread over


def rig_forward(angles: FloatArray, rng: np.random.Generator) -> FloatArray:
    """Rig hand landmarks (N, 21, 3) [m] of (N, 27) finger DoFs [rad], with noise.

    The samples are spread over :data:`RIG_SHAPE_VARIANTS` rig hands whose phalanx and
    thumb lengths carry :data:`BONE_NOISE` relative noise; each sample gets its own hand
    scale (:data:`SCALE_NOISE`) and landmark noise (:data:`LANDMARK_NOISE_M`). DoFs go
    through the rig's anatomical limits first, as in the reconstruction.
    """
    import dataclasses

    import torch

    from retarget_plugins.human import hand_block
    from retarget_plugins.human.rig.model import RigHumanModel
    from retarget_plugins.human.rig.shape import RigShape

    angles = np.atleast_2d(np.asarray(angles, dtype=np.float64))
    N = angles.shape[0]
    base = RigShape.default()
    variant = rng.integers(0, RIG_SHAPE_VARIANTS, size=N)
    out = np.empty((N, N_HAND_LANDMARKS, 3))
    dofs = hand_block.limit_dofs(torch.as_tensor(angles))
    for k in range(RIG_SHAPE_VARIANTS):
        shape = dataclasses.replace(
            base,
            finger_phalanges=base.finger_phalanges
            * np.clip(1.0 + BONE_NOISE * rng.standard_normal((1, 4, 3)), 0.7, 1.3),
            thumb_segments=base.thumb_segments
            * np.clip(1.0 + BONE_NOISE * rng.standard_normal((1, 3)), 0.7, 1.3),
        )
        sel = np.flatnonzero(variant == k)
        if sel.size == 0:
            continue
        d = dofs[sel]
        with torch.no_grad():
            points = RigHumanModel(shape=shape).hand_points(torch.stack([d, d], dim=1))
        out[sel] = points[:, 0].numpy()  # the canonical (left) hand
    scale = np.clip(1.0 + SCALE_NOISE * rng.standard_normal(N), 0.6, 1.5)
    return out * scale[:, None, None] + LANDMARK_NOISE_M * rng.standard_normal(out.shape)


# -- prototypes and the classifier -------------------------------------------------------
@dataclass(frozen=True)
class Prototype:
    """One state's Gaussian in feature space."""

    mean: FloatArray  # (F,)
    cov: FloatArray  # (F, F)

    @property
    def std(self) -> FloatArray:
        return np.sqrt(np.diag(self.cov))


def _floored(cov: FloatArray) -> FloatArray:
    floor = np.array([STD_FLOOR_FEATURE.get(n, STD_FLOOR) for n in FEATURE_NAMES])
    std = np.sqrt(np.diag(cov))
    target = np.maximum(std, floor)
    D = np.diag(target / np.maximum(std, 1e-12))
    return D @ cov @ D


def calibrate(
    forward: HandForward = _finger_angle_forward,
    poses: Mapping[str, FloatArray] = CANONICAL_POSES,
    *,
    seed: int = CALIBRATION_SEED,
    samples: int = CALIBRATION_SAMPLES,
    dof_noise_rad: float = DOF_NOISE_RAD,
) -> dict[str, Prototype]:
    """Prototypes from noisy canonical poses through ``forward`` (see the module docstring).

    Args:
        forward: ``(N, D) angles, rng -> (N, 21, 3)`` hand landmarks.
        poses: state -> (D,) canonical angles [rad].
    """
    rng = np.random.default_rng(seed)
    out: dict[str, Prototype] = {}
    for state in STATES:
        pose = poses[state]
        angles = pose + dof_noise_rad * rng.standard_normal((samples, pose.shape[0]))
        landmarks = forward(angles, rng)
        feats = hand_features(landmarks[:, None]).values[:, 0]
        out[state] = Prototype(mean=feats.mean(axis=0), cov=_floored(np.cov(feats.T)))
    return out


@functools.cache
def calibrated_prototypes() -> dict[str, Prototype]:
    """The default table, calibrated on the rig (:func:`rig_forward`), computed once per
    process (deterministic)."""
    return calibrate(rig_forward, RIG_CANONICAL_POSES)


def apply_overrides(
    prototypes: Mapping[str, Prototype], overrides: Mapping[str, Mapping[str, object]]
) -> dict[str, Prototype]:
    """Prototypes with user overrides: ``{state: {"mean": {feature: v}, "std": {feature: s}}}``.

    A ``mean`` entry replaces that feature's mean; a ``std`` entry rescales that feature's
    row and column of the covariance so its standard deviation becomes ``s`` (the
    correlations stay). Features left out keep their calibrated values.
    """
    out = dict(prototypes)
    index = {n: i for i, n in enumerate(FEATURE_NAMES)}
    for state, spec in overrides.items():
        if state not in prototypes:
            raise ConfigError(
                f"hands.prototypes names unknown state {state!r}; valid: {choices(prototypes)}"
            )
        if not isinstance(spec, Mapping) or set(spec) - {"mean", "std"}:
            raise ConfigError(
                f"hands.prototypes.{state} must be a mapping with 'mean' and/or 'std', got {spec!r}"
            )
        mean = prototypes[state].mean.copy()
        std = prototypes[state].std.copy()
        for key, target in (("mean", mean), ("std", std)):
            values = spec.get(key) or {}
            if not isinstance(values, Mapping):
                raise ConfigError(f"hands.prototypes.{state}.{key} must map features to numbers")
            for name, value in values.items():
                if name not in index:
                    raise ConfigError(
                        f"hands.prototypes.{state}.{key} names unknown feature {name!r}; "
                        f"valid: {choices(FEATURE_NAMES)}"
                    )
                v = float(value)
                if not np.isfinite(v) or (key == "std" and v <= 0):
                    raise ConfigError(
                        f"hands.prototypes.{state}.{key}.{name} must be a finite number"
                        + (" > 0" if key == "std" else "")
                        + f", got {value!r}"
                    )
                target[index[name]] = v
        D = np.diag(std / prototypes[state].std)
        out[state] = Prototype(mean=mean, cov=D @ prototypes[state].cov @ D)
    return out


class PrototypeClassifier:
    """Per-frame Gaussian log-likelihoods of each state (a quadratic discriminant).

    Attributes:
        states: the state names, columns of :meth:`log_likelihood`.
    """

    def __init__(self, prototypes: Mapping[str, Prototype], states: tuple[str, ...]) -> None:
        missing = [s for s in states if s not in prototypes]
        if missing:
            raise ConfigError(f"no prototype for states {missing}; have {choices(prototypes)}")
        self.states = tuple(states)
        self.means = np.stack([prototypes[s].mean for s in states])  # (S, F)
        covs = np.stack([prototypes[s].cov for s in states])  # (S, F, F)
        self.precisions = np.linalg.inv(covs)
        self.log_norm = -0.5 * (np.linalg.slogdet(covs)[1] + N_FEATURES * np.log(2 * np.pi))

    def log_likelihood(self, features: FloatArray) -> FloatArray:
        """(N, S) log p(features | state) of (N, F) features."""
        d = features[:, None, :] - self.means[None]  # (N, S, F)
        mahalanobis2 = np.einsum("nsf,sfg,nsg->ns", d, self.precisions, d)
        return self.log_norm[None] - 0.5 * mahalanobis2

    def classify(self, features: FloatArray) -> list[str]:
        """The most likely state per row of (N, F) features."""
        return [self.states[i] for i in np.argmax(self.log_likelihood(features), axis=1)]
