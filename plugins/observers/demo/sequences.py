"""The demo's sequence library: keyframed signs and reach-to-grasp motions.

Each sequence has four independent tracks (left arm, right arm, left hand, right hand)
of keyframes ``(time [s], value)``. Values are held before the first and after the last
key; between consecutive keys every angle follows a minimum-jerk profile
(10τ³ − 15τ⁴ + 6τ⁵), which starts and ends at rest with zero velocity and acceleration.
Independent tracks let one arm lead the other (the bilateral height relations) and let a
hand change shape while its arm moves.

Every track holds its start value for :data:`REST_HOLD_S`. The paper's sixteen
(:data:`SEQUENCES`) start in the relaxed reference posture (arms hanging, elbows bent
~10°, palms toward the thighs, hands relaxed open), upright and facing a frontal camera,
so frame 0 can serve as the palm calibration frame. The harder ones
(:data:`HARD_SEQUENCES`) contain what real clips do: a torso track (yaw, pitch, roll about
the hip midpoint, minimum-jerk like the others; the arms are posed on the torso and move
with it), a camera that is not frontal or closer, nearly straight arms, a start far from
the reference (``fists_at_face``), two hands close together and hands leaving the image.
Arm keyframes were authored as wrist positions and hand orientations in the body frame
(the upright torso's) and converted to the anatomical angles below with a bounded IK
that favours neutral wrists and keeps the elbows out of the torso; the angles are the
ground truth, and every key lies inside :data:`.skeleton.ARM_RANGES_DEG` (checked when
the library is built).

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
from retarget_plugins.observers.demo.skeleton import (
    ARM_ANGLES,
    ARM_RANGES_DEG,
    HAND_ANGLES,
    N_ARM,
    N_HAND,
    TORSO_ANGLES,
    TORSO_RANGES_DEG,
)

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


class TorsoPose(NamedTuple):
    """Torso orientation [deg] about the hip midpoint (:func:`.skeleton.torso_rotation`)."""

    yaw: float  # turn toward the person's left (+) about the vertical
    pitch: float  # lean forward (+)
    roll: float  # lean toward the person's right (+)

    def radians(self) -> FloatArray:
        return np.deg2rad(np.asarray(self, dtype=np.float64))


UPRIGHT = TorsoPose(0, 0, 0)


class CameraPose(NamedTuple):
    """A sequence's static camera: the frontal camera (2.5 m in front of the shoulder
    midpoint, optical axis horizontal, 0.2 m below the shoulders) moved on a sphere about
    the upright person's shoulder midpoint, which keeps its place in the image.

    Attributes:
        azimuth_deg: camera moved around the person toward the person's left (+) [deg].
        elevation_deg: camera raised above the person, looking down (+) [deg].
        distance_m: from the camera to the shoulder midpoint along the optical axis [m].
    """

    azimuth_deg: float = 0.0
    elevation_deg: float = 0.0
    distance_m: float = 2.5


FRONTAL = CameraPose()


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
TorsoTrack = tuple[tuple[float, TorsoPose], ...]


@dataclass(frozen=True)
class SequenceSpec:
    """One library entry.

    Every track holds its start value for :data:`REST_HOLD_S`, then follows its keys.

    Attributes:
        name: sequence name (``observer.sequence=<name>``).
        kind: ``"sign"`` or ``"grasp"`` (a reach-to-grasp: grasp side, onset and object).
        duration_s: length [s]; frames = round(duration_s · fps · frames_scale) + 1.
        arms: (left, right) keyframe tracks after the start hold, times [s].
        hands: (left, right) handshape tracks after the start hold, times [s].
        grasp_side: 0 (left) / 1 (right) for a reach-to-grasp, else None.
        description: one line for reports.
        torso: torso orientation keys after the start hold, times [s]; the arms and
            hands are posed on the torso and move with it.
        start_torso: the torso's orientation at frame 0 (held for the start hold).
        start_arms: (left, right) arm poses at frame 0; the relaxed :data:`REST` unless
            a sequence starts elsewhere (``fists_at_face``).
        start_hands: (left, right) handshapes at frame 0.
        camera: the static camera.
    """

    name: str
    kind: str
    duration_s: float
    arms: tuple[ArmTrack, ArmTrack]
    hands: tuple[HandTrack, HandTrack]
    grasp_side: int | None = None
    description: str = ""
    torso: TorsoTrack = ()
    start_torso: TorsoPose = UPRIGHT
    start_arms: tuple[ArmPose, ArmPose] = (REST, REST)
    start_hands: tuple[str, str] = ("relaxed", "relaxed")
    camera: CameraPose = FRONTAL

    def __post_init__(self) -> None:
        if self.kind not in ("sign", "grasp") or (self.kind == "grasp") != (
            self.grasp_side is not None
        ):
            raise ValueError(f"{self.name}: kind {self.kind!r} with grasp_side {self.grasp_side}")
        last_key = max(
            (t for track in (*self.arms, *self.hands, self.torso) for t, _ in track), default=0.0
        )
        if last_key > self.duration_s:
            raise ValueError(f"{self.name}: a key at {last_key} s is after the end")
        poses = [*self.start_arms, *(p for track in self.arms for _, p in track)]
        for pose in poses:
            _check_ranges(self.name, "arm", pose, ARM_ANGLES, ARM_RANGES_DEG)
        for torso in (self.start_torso, *(p for _, p in self.torso)):
            _check_ranges(self.name, "torso", torso, TORSO_ANGLES, TORSO_RANGES_DEG)
        shapes = [*self.start_hands, *(v for track in self.hands for _, v in track)]
        unknown = sorted(set(shapes) - set(HANDSHAPES))
        if unknown:
            raise ValueError(
                f"{self.name}: unknown handshapes {unknown}; valid: {list(HANDSHAPES)}"
            )
        if not (np.isfinite(self.camera.distance_m) and self.camera.distance_m > 0):
            raise ValueError(f"{self.name}: camera distance {self.camera.distance_m} m")

    @property
    def bilateral(self) -> bool:
        """Both arms leave the rest posture."""
        return all(
            start != REST or any(p != REST for _, p in track)
            for start, track in zip(self.start_arms, self.arms, strict=True)
        )

    @property
    def moves_torso(self) -> bool:
        """The torso is turned or leaned in some frame."""
        return self.start_torso != UPRIGHT or any(p != UPRIGHT for _, p in self.torso)


def _check_ranges(
    sequence: str,
    part: str,
    pose: tuple[float, ...],
    names: tuple[str, ...],
    ranges: dict[str, tuple[float, float]],
) -> None:
    for name, value in zip(names, pose, strict=True):
        lo, hi = ranges[name]
        if not lo <= value <= hi:
            raise ValueError(
                f"{sequence}: {part} angle {name}={value} deg is outside its anatomical "
                f"range [{lo}, {hi}]"
            )


class Sampled(NamedTuple):
    """A sequence sampled at frame times."""

    arm: FloatArray  # (T, H, 7) [rad]
    hand: FloatArray  # (T, H, N_HAND) [rad]
    states: tuple[tuple[str, ...], tuple[str, ...]]  # per hand, per frame
    torso: FloatArray  # (T, 3) yaw, pitch, roll [rad]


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


def _with_rest(track: tuple[tuple[float, V], ...], start: V) -> list[tuple[float, V]]:
    keys: list[tuple[float, V]] = [(0.0, start), (REST_HOLD_S, start), *track]
    times = [t for t, _ in keys]
    if any(b <= a for a, b in itertools.pairwise(times)):
        raise ValueError(f"keyframe times must increase after the {REST_HOLD_S} s start: {times}")
    return keys


def sample(spec: SequenceSpec, times_s: FloatArray) -> Sampled:
    """Evaluate every track of ``spec`` at (T,) times [s] of the motion's own clock."""
    T = times_s.shape[0]
    arm = np.zeros((T, 2, N_ARM))
    hand = np.zeros((T, 2, N_HAND))
    states: list[tuple[str, ...]] = []
    for side in range(2):
        arm_keys = _with_rest(spec.arms[side], spec.start_arms[side])
        key_t = np.array([t for t, _ in arm_keys])
        key_v = np.stack([pose.radians() for _, pose in arm_keys])
        arm[:, side], _, _ = _interpolate(times_s, key_t, key_v)
        hand_keys = _with_rest(spec.hands[side], spec.start_hands[side])
        shapes = [v for _, v in hand_keys]
        key_t = np.array([t for t, _ in hand_keys])
        key_v = np.stack([HANDSHAPES[s] for s in shapes])
        hand[:, side], seg, s = _interpolate(times_s, key_t, key_v)
        # A frame mid-transition carries the label of the shape it is closer to in time.
        nxt = np.minimum(seg + 1, len(shapes) - 1)
        current = np.where(s < 0.5, seg, nxt)
        states.append(tuple(STATE_OF_SHAPE[shapes[i]] for i in current))
    torso_keys = _with_rest(spec.torso, spec.start_torso)
    key_t = np.array([t for t, _ in torso_keys])
    key_v = np.stack([pose.radians() for _, pose in torso_keys])
    torso, _, _ = _interpolate(times_s, key_t, key_v)
    return Sampled(arm, hand, (states[0], states[1]), torso)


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


def _grasp(
    name: str,
    side: int,
    pre: ArmPose,
    grasp: ArmPose,
    description: str,
    torso: TorsoTrack = (),
) -> SequenceSpec:
    """Reach (rest -> pre-grasp 8 cm behind the object) -> approach -> close -> hold.

    The hand opens fully during the reach and closes into ``grasp`` during the final
    approach; the label switches at the transition's midpoint (the grasp onset). A torso
    track must come to rest by the end of the approach (1.9 s), so the held object does
    not move.
    """
    if any(t > 1.9 for t, _ in torso):
        raise ValueError(f"{name}: the torso must be still once the hand holds the object")
    active_arm: ArmTrack = ((1.4, pre), (1.9, grasp))
    active_hand: HandTrack = ((1.0, "open"), (1.6, "open"), (2.0, "grasp"))
    arms: list[ArmTrack] = [(), ()]
    hands: list[HandTrack] = [(), ()]
    arms[side], hands[side] = active_arm, active_hand
    return SequenceSpec(
        name,
        "grasp",
        3.0,
        (arms[0], arms[1]),
        (hands[0], hands[1]),
        side,
        description,
        torso=torso,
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


def _hard_library() -> dict[str, SequenceSpec]:
    """Sequences with what real clips contain (module docstring); the poses on the torso
    reuse the paper signs' keyframes where the gesture is the same."""
    P, T = ArmPose, TorsoPose
    none: ArmTrack = ()
    relaxed: HandTrack = ()

    def both(track: ArmTrack) -> tuple[ArmTrack, ArmTrack]:
        return track, track

    # Pointing and poking forward (the paper's `you`), the torso turning under it.
    point, poke = P(39, 4, 16, 79, 45, 9, 17), P(52, 4, 19, 60, 40, 4, 14)
    turn_point_you = SequenceSpec(
        "turn_point_you",
        "sign",
        3.6,
        (
            none,
            (
                (1.1, point),
                (1.4, poke),
                (1.7, point),
                (2.3, point),
                (2.6, poke),
                (2.9, point),
                (3.4, REST),
            ),
        ),
        (relaxed, ((0.6, "relaxed"), (1.0, "one"), (2.9, "one"), (3.3, "relaxed"))),
        description="right index points forward and pokes while the torso turns 40 deg to "
        "its left, then 30 deg to its right (yaw changing, ends turned)",
        torso=((1.3, T(40, 0, 0)), (1.9, T(40, 0, 0)), (2.8, T(-30, 0, 0))),
    )

    apart, apart_low = P(25, 5, 5, 117, 4, -5, -18), P(20, 5, 5, 115, 4, -5, -20)
    together = P(30, 0, 26, 106, 21, -21, -19)
    four: HandTrack = ((0.5, "relaxed"), (0.9, "four"), (2.0, "four"), (2.4, "relaxed"))
    turned_meeting = SequenceSpec(
        "turned_meeting",
        "sign",
        3.2,
        (
            ((1.2, apart_low), (1.8, together), (2.0, together), (2.9, REST)),
            ((1.1, apart), (1.7, together), (2.0, together), (2.9, REST)),
        ),
        (four, four),
        description="both four-hands come together, the torso turned 35 deg to its right "
        "and leaning 8 deg forward from frame 0 to the end (held)",
        start_torso=T(-35, 8, 0),
    )

    up, down = P(27, 5, 13, 99, 84, 20, 8), P(17, 3, 14, 78, 83, 3, 7)
    fists: HandTrack = ((0.5, "relaxed"), (0.9, "fist"), (2.3, "fist"), (2.8, "relaxed"))
    lean_forward_can = SequenceSpec(
        "lean_forward_can",
        "sign",
        3.4,
        (
            ((1.1, up), (1.35, down), (1.7, up), (1.95, down), (2.3, down), (3.1, REST)),
            ((1.0, up), (1.25, down), (1.6, up), (1.85, down), (2.3, down), (3.1, REST)),
        ),
        (fists, fists),
        description="both fists move down twice while the torso leans 25 deg forward, "
        "holds, and straightens to 10 deg",
        torso=((0.9, T(0, 25, 0)), (2.4, T(0, 25, 0)), (3.1, T(0, 10, 0))),
    )

    chin, forward_palm_up = P(40, 4, 55, 132, -45, -10, -20), P(33, 4, 5, 75, -85, -8, 0)
    side_camera_thank_you = SequenceSpec(
        "side_camera_thank_you",
        "sign",
        3.6,
        (
            none,
            (
                (1.2, chin),
                (1.45, chin),
                (2.2, forward_palm_up),
                (2.6, forward_palm_up),
                (3.4, REST),
            ),
        ),
        (relaxed, ((0.9, "open"), (2.9, "open"), (3.4, "relaxed"))),
        description="right flat hand from the chin forward, turning palm up, seen by a "
        "camera 35 deg to the person's right and 10 deg above (upright torso)",
        camera=CameraPose(azimuth_deg=-35.0, elevation_deg=10.0),
    )

    base_s, s_up = P(32, 12, 62, 81, 56, -2, 1), P(54, 20, 70, 99, 35, 10, 15)
    s_tap = P(45, 18, 66, 94, 43, 8, 9)
    high_camera_work = SequenceSpec(
        "high_camera_work",
        "sign",
        3.4,
        (
            ((1.0, base_s), (2.2, base_s), (3.0, REST)),
            ((1.2, s_up), (1.4, s_tap), (1.6, s_up), (1.8, s_tap), (2.0, s_up), (2.9, REST)),
        ),
        (fists, fists),
        description="right fist taps the back of the left fist, the torso leaning 15 deg "
        "forward and 10 deg to its left (then held), seen from 30 deg above and 20 deg "
        "to the person's left",
        torso=((1.0, T(0, 15, -10)),),
        camera=CameraPose(azimuth_deg=20.0, elevation_deg=30.0),
    )

    # Horizontal sweep: with the shoulder flexed 90 deg, abduction swings the straight
    # arm in the horizontal plane (forward -> sideways); elbows stay at 6-10 deg.
    forward_flat, sideways_flat = P(90, 0, 0, 8, 80, 0, 0), P(90, 75, 0, 6, 80, 0, 0)
    open_hands: HandTrack = ((0.7, "open"), (3.3, "open"), (3.8, "relaxed"))
    straight_arms_sweep = SequenceSpec(
        "straight_arms_sweep",
        "sign",
        4.0,
        both(
            (
                (1.0, forward_flat),
                (1.3, forward_flat),
                (2.0, sideways_flat),
                (2.4, sideways_flat),
                (3.0, forward_flat),
                (3.2, forward_flat),
                (3.9, REST),
            )
        ),
        (open_hands, open_hands),
        description="both arms nearly straight (elbow < 15 deg), held out forward palms "
        "down and swept out to the sides and back, while the torso turns 30 deg each way",
        torso=((1.3, T(30, 0, 0)), (2.4, T(-30, 0, 0)), (3.4, T(0, 0, 0))),
    )

    # Both fists at the face at frame 0 (a guard in front of the chin), held, then both
    # open hands offered forward palm up, then the arms rest at the sides.
    guard = P(60, -15, 19, 128, -10, -13, 12)
    offer, offer_out = P(27, -4, -1, 74, -83, -7, -4), P(48, -4, -44, 39, -54, 9, -1)
    offer_hands: HandTrack = ((1.1, "fist"), (1.5, "open"), (2.4, "open"), (2.9, "relaxed"))
    fists_at_face = SequenceSpec(
        "fists_at_face",
        "sign",
        3.8,
        both(((1.1, guard), (1.6, offer), (2.0, offer_out), (2.3, offer_out), (3.0, REST))),
        (offer_hands, offer_hands),
        description="starts with both fists at the face (held 1.1 s), opens both hands "
        "forward palm up, then rests the arms at the sides (the last 0.8 s)",
        start_arms=(guard, guard),
        start_hands=("fist", "fist"),
    )

    # An 18 cm box held between flat palms in front of the chest (wrists 18 cm apart, the
    # nearest landmarks 10 cm): level, tilted 25 deg about the forward axis (the left hand
    # up, then the right), turned 20 deg about the vertical (the left hand back).
    box_level = P(23, -4, 19, 98, 3, -16, 11)
    box_tilt_up, box_tilt_down = P(29, -7, 15, 102, 33, 3, 14), P(21, -4, 20, 95, -23, -25, 7)
    box_yaw_back, box_yaw_forward = P(21, -4, 25, 104, 16, -33, 12), P(29, -2, 19, 91, -8, -1, 11)
    box_hands: HandTrack = ((0.8, "open"), (3.3, "open"), (3.7, "relaxed"))
    box_turn = SequenceSpec(
        "box_turn",
        "sign",
        4.0,
        (
            (
                (1.1, box_level),
                (1.4, box_level),
                (1.9, box_tilt_up),
                (2.4, box_tilt_down),
                (2.8, box_yaw_back),
                (3.1, box_level),
                (3.7, REST),
            ),
            (
                (1.1, box_level),
                (1.4, box_level),
                (1.9, box_tilt_down),
                (2.4, box_tilt_up),
                (2.8, box_yaw_forward),
                (3.1, box_level),
                (3.7, REST),
            ),
        ),
        (box_hands, box_hands),
        description="bimanual manipulation: an 18 cm box held between flat palms is tilted "
        "both ways and turned, the torso turned 30 deg to its right throughout and "
        "leaning 10 deg forward and 8 deg to its right mid-sequence",
        start_torso=T(-30, 0, 0),
        torso=((1.8, T(-30, 10, 8)), (3.0, T(-30, 10, 8)), (3.6, T(-30, 0, 0))),
    )

    overhead = P(165, 20, 0, 10, 0, 0, 0)
    hands_above_frame = SequenceSpec(
        "hands_above_frame",
        "sign",
        3.8,
        both(((1.2, overhead), (2.6, overhead), (3.5, REST))),
        (open_hands, open_hands),
        description="a close camera (1.6 m): both open hands raised overhead above the "
        "image's top edge for ~1.5 s while the torso leans 12 deg to each side",
        torso=((1.5, T(0, 0, -12)), (2.0, T(0, 0, 12)), (2.5, T(0, 0, 0))),
        camera=CameraPose(distance_m=1.6),
    )

    reach_forward, reach_sideways = P(90, 0, 0, 8, 0, 0, 0), P(90, 90, 0, 8, 0, 0, 0)
    sweep_out_side = SequenceSpec(
        "sweep_out_side",
        "sign",
        3.8,
        (
            none,
            (
                (1.1, reach_forward),
                (1.8, reach_sideways),
                (2.4, reach_sideways),
                (3.0, reach_forward),
                (3.6, REST),
            ),
        ),
        (relaxed, ((0.7, "open"), (3.2, "open"), (3.6, "relaxed"))),
        description="a close camera (1.4 m): the straight right arm sweeps from forward "
        "out past the image's side edge and back, the torso leaning 15 deg to its right",
        torso=((1.0, T(0, 0, 15)), (2.8, T(0, 0, 15)), (3.4, T(0, 0, 0))),
        camera=CameraPose(distance_m=1.4),
    )

    grasp_turned_right = _grasp(
        "grasp_turned_right",
        1,
        P(18, 11, 4, 77, -11, -1, 8),
        P(36, 5, 5, 40, -7, 0, 1),
        "the torso turns 35 deg to its right while the right hand grasps an upright "
        "object in front of it at waist height",
        torso=((1.6, T(-35, 0, 0)),),
    )
    grasp_leaning_left = _grasp(
        "grasp_leaning_left",
        0,
        P(16, 8, 5, 74, -9, -1, 13),
        P(35, 4, 6, 30, -6, 0, 4),
        "the torso leans 25 deg forward while the left hand grasps a low object far in front",
        torso=((1.7, T(0, 25, 0)),),
    )
    specs = [
        turn_point_you,
        turned_meeting,
        lean_forward_can,
        side_camera_thank_you,
        high_camera_work,
        straight_arms_sweep,
        fists_at_face,
        box_turn,
        hands_above_frame,
        sweep_out_side,
        grasp_turned_right,
        grasp_leaning_left,
    ]
    return {spec.name: spec for spec in specs}


SEQUENCES: dict[str, SequenceSpec] = _library()
HARD_SEQUENCES: dict[str, SequenceSpec] = _hard_library()
LIBRARY: dict[str, SequenceSpec] = {**SEQUENCES, **HARD_SEQUENCES}
