"""The demo's sequence library: keyframed signs and reach-to-grasp motions.

Each sequence has four independent tracks (left arm, right arm, left hand, right hand)
of keyframes ``(time [s], value)``. Values are held before the first and after the last
key; between consecutive keys every angle follows a minimum-jerk profile
(10τ³ − 15τ⁴ + 6τ⁵), which starts and ends at rest with zero velocity and acceleration.
Independent tracks let one arm lead the other (the bilateral height relations) and let a
hand change shape while its arm moves.

Every track starts in the relaxed reference posture (arms hanging, elbows bent ~10°,
palms toward the thighs, hands relaxed open) and holds it for :data:`REST_HOLD_S`, so
frame 0 can serve as the palm calibration frame. Arm keyframes were authored as wrist
positions and hand orientations in the body frame and converted to the anatomical angles
below with a bounded IK that favours neutral wrists; the angles are the ground truth.

The sign forms are simplified one- or two-handed citation forms of the paper's ten signs;
they are not meant to be linguistically exact, only to exercise the geometry the method
transfers (elbow flexion, forearm directions, pronation/supination, bilateral relations,
handshapes).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import NamedTuple, TypeVar

import numpy as np

from retarget_framework.types import FloatArray, IntArray
from retarget_plugins.observers.demo.skeleton import HAND_ANGLES, N_ARM, N_HAND

REST_HOLD_S = 0.4  # [s] relaxed posture at the start of every sequence (12 frames at 30 fps)

HAND_STATES: tuple[str, ...] = ("open", "fist", "one", "two", "three", "four", "thumb", "grasp")


class ArmPose(NamedTuple):
    """Anatomical arm angles [deg] (see :mod:`.skeleton` for their definitions)."""

    shoulder_flex: float
    shoulder_abd: float
    shoulder_rot: float
    elbow_flex: float
    pronation: float
    wrist_flex: float
    wrist_dev: float

    def radians(self) -> FloatArray:
        return np.deg2rad(np.asarray(self, dtype=np.float64))


REST = ArmPose(0, 6, 0, 10, 0, 0, 0)


def _hand(
    fingers: tuple[tuple[float, float, float, float], ...],
    thumb: tuple[float, float, float, float],
) -> FloatArray:
    """Hand-angle vector [rad] from four (splay, MCP, PIP, DIP) tuples and the thumb's
    (abduction, opposition, MCP, IP), all in degrees."""
    values = np.deg2rad(np.array([*np.ravel(fingers), *thumb], dtype=np.float64))
    if values.shape != (N_HAND,):
        raise ValueError(f"a handshape needs {N_HAND} angles ({', '.join(HAND_ANGLES)})")
    return values


_STRAIGHT = (0.0, 0.0, 0.0)
_CURLED = (85.0, 100.0, 55.0)  # MCP, PIP, DIP of a finger in a fist [deg]
_THUMB_OVER = (15.0, 50.0, 40.0, 35.0)  # thumb wrapped over the curled fingers
_SPLAY = (-6.0, 0.0, 5.0, 10.0)  # index .. little [deg]


def _fingers(*extended: bool, splay: float = 1.0) -> tuple[tuple[float, float, float, float], ...]:
    return tuple(
        (splay * s, *(_STRAIGHT if up else _CURLED)) for s, up in zip(_SPLAY, extended, strict=True)
    )


# Handshape presets; "relaxed" is the resting hand (slightly curled) and is labelled "open".
HANDSHAPES: dict[str, FloatArray] = {
    "relaxed": _hand(tuple((s * 0.5, 10.0, 15.0, 8.0) for s in _SPLAY), (30.0, 20.0, 10.0, 10.0)),
    "open": _hand(_fingers(True, True, True, True), (40.0, 15.0, 5.0, 5.0)),
    "fist": _hand(_fingers(False, False, False, False, splay=0.3), _THUMB_OVER),
    "one": _hand(_fingers(True, False, False, False, splay=0.3), _THUMB_OVER),
    "two": _hand(_fingers(True, True, False, False, splay=1.3), _THUMB_OVER),
    "three": _hand(_fingers(True, True, True, False, splay=1.3), _THUMB_OVER),
    "four": _hand(_fingers(True, True, True, True, splay=1.3), (10.0, 70.0, 30.0, 30.0)),
    "thumb": _hand(_fingers(False, False, False, False, splay=0.3), (60.0, 0.0, 0.0, 0.0)),
    "grasp": _hand(tuple((s * 0.5, 45.0, 55.0, 25.0) for s in _SPLAY), (45.0, 65.0, 15.0, 15.0)),
}
STATE_OF_SHAPE: dict[str, str] = {name: name for name in HAND_STATES} | {"relaxed": "open"}

# Grasp centre (axis of the grasped cylinder) in the right hand frame [m]: distal over
# the proximal phalanges, palmar by the object's radius plus soft tissue.
GRASP_POINT_HAND: FloatArray = np.array([0.08, 0.0, 0.045])

V = TypeVar("V")
ArmTrack = tuple[tuple[float, ArmPose], ...]
HandTrack = tuple[tuple[float, str], ...]


@dataclass(frozen=True)
class SequenceSpec:
    """One library entry.

    Attributes:
        name: sequence name (``observer.sequence=<name>``).
        kind: ``"sign"`` or ``"grasp"``.
        duration_s: length [s]; frames = round(duration_s · fps · frames_scale) + 1.
        arms: (left, right) keyframe tracks after the rest hold, times [s].
        hands: (left, right) handshape tracks after the rest hold, times [s].
        grasp_side: 0 (left) / 1 (right) for a reach-to-grasp, else None.
        description: one line for reports.
    """

    name: str
    kind: str
    duration_s: float
    arms: tuple[ArmTrack, ArmTrack]
    hands: tuple[HandTrack, HandTrack]
    grasp_side: int | None = None
    description: str = ""

    @property
    def bilateral(self) -> bool:
        """Both arms leave the rest posture."""
        return all(any(p != REST for _, p in track) for track in self.arms)


class Sampled(NamedTuple):
    """A sequence sampled at frame times."""

    arm: FloatArray  # (T, H, 7) [rad]
    hand: FloatArray  # (T, H, N_HAND) [rad]
    states: tuple[tuple[str, ...], tuple[str, ...]]  # per hand, per frame


def minimum_jerk(tau: FloatArray) -> FloatArray:
    """Normalised minimum-jerk position profile on [0, 1]."""
    t = np.clip(tau, 0.0, 1.0)
    return t**3 * (10.0 - 15.0 * t + 6.0 * t**2)


def _interpolate(
    times: FloatArray, key_times: FloatArray, values: FloatArray
) -> tuple[FloatArray, IntArray, FloatArray]:
    """Piecewise minimum-jerk interpolation of (N, D) key values at (T,) times.

    Returns the (T, D) samples, the (T,) index of the segment's start key and the (T,)
    phase s in [0, 1] within it.
    """
    last = len(key_times) - 1
    seg = np.clip(np.searchsorted(key_times, times, side="right") - 1, 0, last).astype(np.int64)
    nxt = np.minimum(seg + 1, last)
    span = key_times[nxt] - key_times[seg]
    tau = np.divide(times - key_times[seg], span, out=np.zeros_like(times), where=span > 0)
    s = minimum_jerk(tau)
    out = values[seg] + s[:, None] * (values[nxt] - values[seg])
    return out, seg, s


def _with_rest(track: tuple[tuple[float, V], ...], rest: V) -> list[tuple[float, V]]:
    keys: list[tuple[float, V]] = [(0.0, rest), (REST_HOLD_S, rest), *track]
    times = [t for t, _ in keys]
    if any(b <= a for a, b in itertools.pairwise(times)):
        raise ValueError(f"keyframe times must increase after the {REST_HOLD_S} s rest: {times}")
    return keys


def sample(spec: SequenceSpec, times_s: FloatArray) -> Sampled:
    """Evaluate every track of ``spec`` at (T,) times [s] of the motion's own clock."""
    T = times_s.shape[0]
    arm = np.zeros((T, 2, N_ARM))
    hand = np.zeros((T, 2, N_HAND))
    states: list[tuple[str, ...]] = []
    for side in range(2):
        arm_keys = _with_rest(spec.arms[side], REST)
        key_t = np.array([t for t, _ in arm_keys])
        key_v = np.stack([pose.radians() for _, pose in arm_keys])
        arm[:, side], _, _ = _interpolate(times_s, key_t, key_v)
        hand_keys = _with_rest(spec.hands[side], "relaxed")
        shapes = [v for _, v in hand_keys]
        key_t = np.array([t for t, _ in hand_keys])
        key_v = np.stack([HANDSHAPES[s] for s in shapes])
        hand[:, side], seg, s = _interpolate(times_s, key_t, key_v)
        # A frame mid-transition carries the label of the shape it is closer to in time.
        nxt = np.minimum(seg + 1, len(shapes) - 1)
        current = np.where(s < 0.5, seg, nxt)
        states.append(tuple(STATE_OF_SHAPE[shapes[i]] for i in current))
    return Sampled(arm, hand, (states[0], states[1]))


def _sign(
    name: str,
    duration_s: float,
    left: ArmTrack,
    right: ArmTrack,
    left_hand: HandTrack,
    right_hand: HandTrack,
    description: str,
) -> SequenceSpec:
    return SequenceSpec(
        name, "sign", duration_s, (left, right), (left_hand, right_hand), None, description
    )


def _grasp(name: str, side: int, pre: ArmPose, grasp: ArmPose, description: str) -> SequenceSpec:
    """Reach (rest -> pre-grasp 8 cm behind the object) -> approach -> close -> hold.

    The hand opens fully during the reach and closes into ``grasp`` during the final
    approach; the label switches at the transition's midpoint (the grasp onset).
    """
    active_arm: ArmTrack = ((1.4, pre), (1.9, grasp))
    active_hand: HandTrack = ((1.0, "open"), (1.6, "open"), (2.0, "grasp"))
    arms: list[ArmTrack] = [(), ()]
    hands: list[HandTrack] = [(), ()]
    arms[side], hands[side] = active_arm, active_hand
    return SequenceSpec(
        name, "grasp", 3.0, (arms[0], arms[1]), (hands[0], hands[1]), side, description
    )


def _library() -> dict[str, SequenceSpec]:
    P = ArmPose
    none: ArmTrack = ()
    relaxed: HandTrack = ()

    chin = P(40, 4, 55, 132, -45, -10, -20)
    forward_palm_up = P(33, 4, 5, 75, -85, -8, 0)
    thank_you = _sign(
        "thank_you",
        3.6,
        none,
        ((1.2, chin), (1.45, chin), (2.2, forward_palm_up), (2.6, forward_palm_up), (3.4, REST)),
        relaxed,
        ((0.9, "open"), (2.9, "open"), (3.4, "relaxed")),
        "right flat hand from the chin forward and down, turning palm up",
    )

    top = P(24, 6, 20, 99, -15, -20, 25)
    top_low = P(20, 6, 20, 92, -15, -20, 25)
    bottom = P(20, 5, 25, 40, -18, -12, -15)
    person = _sign(
        "person",
        3.5,
        ((1.2, top_low), (1.5, top_low), (2.2, bottom), (2.4, bottom), (3.3, REST)),
        ((1.1, top), (1.3, top), (2.0, bottom), (2.4, bottom), (3.2, REST)),
        ((0.9, "open"), (2.6, "open"), (3.1, "relaxed")),
        ((0.9, "open"), (2.6, "open"), (3.1, "relaxed")),
        "both flat hands, palms facing, move down in front of the torso; the right leads",
    )

    point = P(39, 4, 16, 79, 45, 9, 17)
    poke = P(52, 4, 19, 60, 40, 4, 14)
    you = _sign(
        "you",
        3.6,
        none,
        (
            (1.1, point),
            (1.4, poke),
            (1.7, point),
            (2.0, poke),
            (2.3, point),
            (2.6, point),
            (3.4, REST),
        ),
        relaxed,
        ((0.6, "relaxed"), (1.0, "one"), (2.6, "one"), (3.0, "relaxed")),
        "right index points forward at the viewer, two pokes",
    )

    up = P(27, 5, 13, 99, 84, 20, 8)
    down = P(17, 3, 14, 78, 83, 3, 7)
    can = _sign(
        "can",
        3.4,
        ((1.1, up), (1.35, down), (1.7, up), (1.95, down), (2.3, down), (3.1, REST)),
        ((1.0, up), (1.25, down), (1.6, up), (1.85, down), (2.3, down), (3.1, REST)),
        ((0.5, "relaxed"), (0.9, "fist"), (2.3, "fist"), (2.8, "relaxed")),
        ((0.5, "relaxed"), (0.9, "fist"), (2.3, "fist"), (2.8, "relaxed")),
        "both fists, palms down, move down sharply twice; the left lags slightly",
    )

    base_h = P(44, 19, 72, 92, 43, 1, 2)
    h_up = P(49, 20, 57, 106, 31, 12, 22)
    h_tap = P(40, 18, 52, 103, 38, 12, 16)
    name = _sign(
        "name",
        3.3,
        ((1.2, base_h), (2.0, base_h), (2.7, REST)),
        (
            (1.0, h_up),
            (1.3, h_up),
            (1.5, h_tap),
            (1.7, h_up),
            (1.9, h_tap),
            (2.1, h_up),
            (2.4, h_up),
            (3.1, REST),
        ),
        ((0.7, "relaxed"), (1.1, "two"), (2.0, "two"), (2.4, "relaxed")),
        ((0.5, "relaxed"), (0.9, "two"), (2.4, "two"), (2.8, "relaxed")),
        "right H-hand taps twice on top of the left H-hand (kept 4 cm apart)",
    )

    thumb_up = P(17, 9, 17, 101, -6, -18, 0)
    thumb_forward = P(34, 8, 20, 84, -10, -19, -2)
    good = _sign(
        "good",
        3.2,
        none,
        ((1.1, thumb_up), (1.5, thumb_forward), (2.2, thumb_forward), (3.0, REST)),
        relaxed,
        ((0.5, "relaxed"), (0.9, "thumb"), (2.2, "thumb"), (2.7, "relaxed")),
        "right thumbs-up in front of the chest, pushed forward",
    )

    base_s = P(32, 12, 62, 81, 56, -2, 1)
    s_up = P(54, 20, 70, 99, 35, 10, 15)
    s_tap = P(45, 18, 66, 94, 43, 8, 9)
    work = _sign(
        "work",
        3.1,
        ((1.0, base_s), (2.0, base_s), (2.8, REST)),
        ((1.1, s_up), (1.3, s_tap), (1.5, s_up), (1.7, s_tap), (1.9, s_up), (2.7, REST)),
        ((0.5, "relaxed"), (0.9, "fist"), (2.0, "fist"), (2.4, "relaxed")),
        ((0.5, "relaxed"), (0.9, "fist"), (2.0, "fist"), (2.4, "relaxed")),
        "right fist taps twice on the back of the left fist, palms down",
    )

    apart = P(25, 5, 5, 117, 4, -5, -18)
    apart_low = P(20, 5, 5, 115, 4, -5, -20)
    together = P(30, 0, 26, 106, 21, -21, -19)
    meeting = _sign(
        "meeting",
        3.2,
        ((1.2, apart_low), (1.8, together), (2.0, together), (2.9, REST)),
        ((1.1, apart), (1.7, together), (2.0, together), (2.8, REST)),
        ((0.5, "relaxed"), (0.9, "four"), (2.0, "four"), (2.4, "relaxed")),
        ((0.5, "relaxed"), (0.9, "four"), (2.0, "four"), (2.4, "relaxed")),
        "both four-hands, fingers up and palms facing, come together",
    )

    self_point = P(50, 22, 75, 114, 36, 0, -22)
    self_tap = P(48, 21, 75, 117, 37, 2, -20)
    i = _sign(
        "i",
        3.0,
        none,
        ((1.2, self_point), (1.4, self_tap), (1.6, self_point), (2.0, self_point), (2.8, REST)),
        relaxed,
        ((0.5, "relaxed"), (0.9, "one"), (2.0, "one"), (2.4, "relaxed")),
        "right index points at the signer's own chest",
    )

    heart = P(35, 4, 71, 108, -41, 6, -14)
    love = _sign(
        "love",
        3.3,
        none,
        ((1.3, heart), (2.3, heart), (3.1, REST)),
        relaxed,
        ((0.6, "relaxed"), (1.0, "fist"), (2.3, "fist"), (2.7, "relaxed")),
        "right fist held over the heart, palm toward the chest",
    )

    grasps = [
        _grasp(
            "grasp_right_mid",
            1,
            P(18, 14, -2, 71, -12, 28, -1),
            P(31, 11, 12, 54, -15, 18, -6),
            "right hand grasps an upright object in front at waist height",
        ),
        _grasp(
            "grasp_right_high",
            1,
            P(49, 35, 11, 84, -41, 10, 35),
            P(62, 31, 30, 70, -48, 2, 27),
            "right hand grasps an object on a shelf at shoulder height",
        ),
        _grasp(
            "grasp_right_low",
            1,
            P(0, 8, 17, 87, 78, 15, 7),
            P(13, 6, 23, 57, 72, 0, 7),
            "right hand grasps a low object from above, palm down",
        ),
        _grasp(
            "grasp_right_center",
            1,
            P(27, 11, 26, 72, -20, 16, 3),
            P(41, 4, 43, 52, -29, 7, -6),
            "right hand grasps an object straight ahead on the midline",
        ),
        _grasp(
            "grasp_left_mid",
            0,
            P(18, 14, -2, 71, -12, 28, -1),
            P(31, 11, 12, 54, -15, 18, -6),
            "left hand grasps an upright object in front at waist height",
        ),
        _grasp(
            "grasp_left_high",
            0,
            P(18, 35, 3, 115, -44, 4, 35),
            P(36, 35, 28, 104, -50, -11, 26),
            "left hand grasps an object in front of the chest",
        ),
    ]
    signs = [person, you, can, name, good, work, meeting, i, love, thank_you]
    return {spec.name: spec for spec in [*signs, *grasps]}


SEQUENCES: dict[str, SequenceSpec] = _library()
