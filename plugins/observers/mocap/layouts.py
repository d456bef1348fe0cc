"""Joint layouts of 3D motion files and their map into the product's landmarks.

A layout is an ordered tuple of joint names in one vocabulary (SMPL-X's names, with the
fingertips called ``<side>_<finger>_tip``); :func:`landmarks` gathers the body keypoints
(:data:`~retarget_framework.types.BODY_KEYPOINTS`) and the two 21-landmark OpenPose hands
from any such layout by name, so BVH skeletons (named joints) use the same map as the
fixed-order arrays. A landmark the layout lacks is NaN.

Finger joints map onto the OpenPose hand as SMPL-X's own OpenPose regressor does (thumb
1-3 = CMC, MCP, IP; index/middle/ring/pinky 1-3 = MCP, PIP, DIP; then the tip). SMPL-H and
the 55 SMPL-X joints have no fingertips: each tip is extrapolated along its distal
phalanx (:data:`TIP_EXTENSION`), and the motion says so in a note.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from retarget_framework.errors import InputError, choices
from retarget_framework.types import BODY_KEYPOINTS, SIDES, FloatArray
from retarget_plugins.observers.mediapipe_layout import POSE33_NAMES

FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "pinky")
# Distal phalanx length as a fraction of the middle one (thumb: of the proximal one), for
# layouts without fingertips: adult hand means (the demo rig's hand: 0.74-0.95).
TIP_EXTENSION = 0.8


def hand_joint_names(side: str) -> tuple[str, ...]:
    """The 21 joint names of one hand in OpenPose order (wrist, then each finger base to tip)."""
    return (
        f"{side}_wrist",
        *(f"{side}_{finger}{j}" for finger in FINGERS for j in ("1", "2", "3", "_tip")),
    )


# The product's hand landmarks as joint names, per side (index 0 = left).
HAND_NAMES: tuple[tuple[str, ...], tuple[str, ...]] = (
    hand_joint_names(SIDES[0]),
    hand_joint_names(SIDES[1]),
)

_SMPL_BODY = (
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
)
# SMPL-H / SMPL-X hand joints per side, in the models' order (index, middle, pinky, ring,
# thumb; three joints each).
_MODEL_FINGER_ORDER = ("index", "middle", "pinky", "ring", "thumb")


def _model_hand(side: str) -> tuple[str, ...]:
    return tuple(f"{side}_{finger}{j}" for finger in _MODEL_FINGER_ORDER for j in (1, 2, 3))


# The orders of smplx/joint_names.py (github.com/vchoutas/smplx): JOINT_NAMES (SMPL-X) and
# SMPLH_JOINT_NAMES, renamed only where the vocabulary needs it: SMPL-X's fingertips
# ("left_thumb", ...) are "<side>_<finger>_tip" here, its "left_eye_smplhf" eyeball joints
# "left_eyeball".
SMPLH: tuple[str, ...] = (*_SMPL_BODY, *_model_hand("left"), *_model_hand("right"))
SMPLX55: tuple[str, ...] = (
    *_SMPL_BODY,
    "jaw",
    "left_eyeball",
    "right_eyeball",
    *_model_hand("left"),
    *_model_hand("right"),
)
_SMPLX_FACE_51 = (
    *(f"right_eye_brow{i}" for i in range(1, 6)),
    *(f"left_eye_brow{i}" for i in range(5, 0, -1)),
    *(f"nose{i}" for i in range(1, 5)),
    "right_nose_2",
    "right_nose_1",
    "nose_middle",
    "left_nose_1",
    "left_nose_2",
    *(f"right_eye{i}" for i in range(1, 7)),
    "left_eye4",
    "left_eye3",
    "left_eye2",
    "left_eye1",
    "left_eye6",
    "left_eye5",
    "right_mouth_1",
    "right_mouth_2",
    "right_mouth_3",
    "mouth_top",
    "left_mouth_3",
    "left_mouth_2",
    "left_mouth_1",
    "left_mouth_5",
    "left_mouth_4",
    "mouth_bottom",
    "right_mouth_4",
    "right_mouth_5",
    "right_lip_1",
    "right_lip_2",
    "lip_top",
    "left_lip_2",
    "left_lip_1",
    "left_lip_3",
    "lip_bottom",
    "right_lip_3",
)
# The 127 joints of an SMPL-X forward pass (smplx.SMPLX(..., use_face_contour=False)
# output.joints): the 55 model joints, 21 vertex landmarks, 51 face landmarks.
SMPLX: tuple[str, ...] = (
    *SMPLX55,
    "nose",
    "right_eye",
    "left_eye",
    "right_ear",
    "left_ear",
    "left_big_toe",
    "left_small_toe",
    "left_heel",
    "right_big_toe",
    "right_small_toe",
    "right_heel",
    *(f"left_{finger}_tip" for finger in FINGERS),
    *(f"right_{finger}_tip" for finger in FINGERS),
    *_SMPLX_FACE_51,
)
# Two MANO hands, left then right, each in the common 21-keypoint order (manopth's and
# FreiHAND's: wrist, thumb, index, middle, ring, little, base to tip) = OpenPose's.
MANO2: tuple[str, ...] = (*HAND_NAMES[0], *HAND_NAMES[1])
# MediaPipe Pose landmarks (mediapipe.solutions.pose.PoseLandmark order). Its "pinky" and
# "index" points are the knuckles (MCP) of those fingers, its "thumb" the thumb's MCP
# (BlazePose's "#1 knuckle" and "thumb #2 knuckle"): three of the 21 hand landmarks.
_MEDIAPIPE_RENAME = {
    "left_pinky": "left_pinky1",
    "right_pinky": "right_pinky1",
    "left_index": "left_index1",
    "right_index": "right_index1",
    "left_thumb": "left_thumb2",
    "right_thumb": "right_thumb2",
    "left_foot_index": "left_big_toe",
    "right_foot_index": "right_big_toe",
}
MEDIAPIPE_WORLD: tuple[str, ...] = tuple(
    _MEDIAPIPE_RENAME.get(n.lower(), n.lower()) for n in POSE33_NAMES
)

# Fixed-order layouts by name; "bvh" takes its names from the file.
LAYOUTS: dict[str, tuple[str, ...]] = {
    "smplx": SMPLX,
    "smplx55": SMPLX55,
    "smplh": SMPLH,
    "mano2": MANO2,
    "mediapipe_world": MEDIAPIPE_WORLD,
}
BVH = "bvh"
LAYOUT_NAMES: tuple[str, ...] = (*LAYOUTS, BVH)
BY_JOINT_COUNT: dict[int, str] = {len(names): name for name, names in LAYOUTS.items()}

# A joint that lies in front of another on any person (the face before the neck, the toes
# before the ankles): the left/right check's evidence of which way the body faces.
FRONT_PAIRS: tuple[tuple[str, str], ...] = (
    ("neck", "nose"),
    ("head", "left_eyeball"),
    ("head", "right_eyeball"),
    ("left_ankle", "left_foot"),
    ("right_ankle", "right_foot"),
    ("left_ankle", "left_big_toe"),
    ("right_ankle", "right_big_toe"),
    ("left_heel", "left_big_toe"),
    ("right_heel", "right_big_toe"),
)


def infer_layout(joint_count: int, where: str) -> str:
    """The layout an array of ``joint_count`` joints is in, or an error listing them."""
    layout = BY_JOINT_COUNT.get(joint_count)
    if layout is None:
        known = ", ".join(f"{name} ({len(names)})" for name, names in LAYOUTS.items())
        raise InputError(
            f"{where}: {joint_count} joints match no known layout ({known}); set "
            f"observer.layout to one of {choices(LAYOUTS)} if the joints are in one of "
            "these orders"
        )
    return layout


def layout_names(layout: str, joint_count: int, where: str) -> tuple[str, ...]:
    """The joint names of a fixed-order layout, checked against the file's joint count."""
    names = LAYOUTS.get(layout)
    if names is None:
        raise InputError(
            f"{where}: observer.layout={layout!r} is not a joint-array layout; valid: "
            f"{choices(LAYOUTS)} (and {BVH!r} for .bvh files)"
        )
    if len(names) != joint_count:
        raise InputError(
            f"{where}: observer.layout={layout} has {len(names)} joints, the file "
            f"{joint_count}; layouts by joint count: "
            + ", ".join(f"{n} → {name}" for n, name in BY_JOINT_COUNT.items())
        )
    return names


class Landmarks(NamedTuple):
    """A motion's landmarks in the file's frame; NaN where the layout lacks one."""

    body: FloatArray  # (T, K, 3) BODY_KEYPOINTS
    hands: FloatArray  # (T, 2, 21, 3) OpenPose order
    front: FloatArray  # (T, P, 2, 3) (back, front) joint pairs of FRONT_PAIRS it has
    notes: tuple[str, ...]


def landmarks(joints: FloatArray, names: Sequence[str]) -> Landmarks:
    """Gather (T, J, 3) joints named ``names`` into :class:`Landmarks`.

    The neck, when the layout has none, is the shoulder midpoint; fingertips a layout
    lacks are extrapolated from its distal joints (:data:`TIP_EXTENSION`)."""
    where = {name: i for i, name in enumerate(names)}
    T = joints.shape[0]

    def get(name: str) -> FloatArray:
        i = where.get(name)
        return joints[:, i] if i is not None else np.full((T, 3), np.nan)

    body = np.stack([get(name) for name in BODY_KEYPOINTS], axis=1)
    notes: list[str] = []
    neck = BODY_KEYPOINTS.index("neck")
    if "neck" not in where:
        body[:, neck] = 0.5 * (get("left_shoulder") + get("right_shoulder"))
    hands = np.stack([np.stack([get(n) for n in side], axis=1) for side in HAND_NAMES], axis=1)
    extrapolated = []
    for h, side in enumerate(SIDES):
        for f, finger in enumerate(FINGERS):
            tip = 4 * f + 4
            if f"{side}_{finger}_tip" in where or f"{side}_{finger}3" not in where:
                continue
            distal, middle = hands[:, h, tip - 1], hands[:, h, tip - 2]
            hands[:, h, tip] = distal + TIP_EXTENSION * (distal - middle)
            extrapolated.append(f"{side} {finger}")
    if extrapolated:
        notes.append(
            f"the layout has no fingertips: {len(extrapolated)} tips extrapolated along the "
            f"distal phalanx ({TIP_EXTENSION:g} × the middle one)"
        )
    pairs = [(a, b) for a, b in FRONT_PAIRS if a in where and b in where]
    front = (
        np.stack([np.stack([get(a), get(b)], axis=1) for a, b in pairs], axis=1)
        if pairs
        else np.zeros((T, 0, 2, 3))
    )
    return Landmarks(body=body, hands=hands, front=front, notes=tuple(notes))


# BVH joint names vary by exporter (CMU, Mixamo, MotionBuilder, DAZ...). Each product name
# lists the names it goes by, lower case without separators or a "namespace:" prefix, in
# priority order: CMU's LeftShoulder is the clavicle, so an "arm" joint wins over it.
_SIDE_WORDS = ("left", "l")
_BVH_SIDED: dict[str, tuple[str, ...]] = {
    "shoulder": ("arm", "upperarm", "uparm", "shldr", "shoulder"),
    "elbow": ("forearm", "lowerarm", "elbow"),
    "wrist": ("hand", "wrist"),
    "hip": ("upleg", "upperleg", "thigh", "hip"),
    "ankle": ("foot", "ankle"),
    "foot": ("toebase", "toe", "toes"),
}
_BVH_FINGERS: dict[str, tuple[str, ...]] = {
    "thumb": ("thumb",),
    "index": ("index",),
    "middle": ("middle",),
    "ring": ("ring",),
    "pinky": ("pinky", "little"),
}
_BVH_CENTRE: dict[str, tuple[str, ...]] = {
    "neck": ("neck", "neck1"),
    "head": ("head",),
    "nose": ("nose",),
    "pelvis": ("hips", "pelvis", "root"),
}


def _bvh_key(name: str) -> str:
    return "".join(c for c in name.rsplit(":", 1)[-1].lower() if c.isalnum())


def _bvh_candidates() -> dict[str, tuple[str, ...]]:
    """Product joint name -> the BVH keys it goes by, in priority order."""
    out = dict(_BVH_CENTRE)
    for side in SIDES:
        words = (side, side[0])
        for part, aliases in _BVH_SIDED.items():
            out[f"{side}_{part}"] = tuple(w + a for a in aliases for w in words)
        for finger, aliases in _BVH_FINGERS.items():
            stems = [w + h + a for a in aliases for w in words for h in ("hand", "")]
            for k in (1, 2, 3):
                out[f"{side}_{finger}{k}"] = tuple(f"{s}{k}" for s in stems)
            out[f"{side}_{finger}_tip"] = tuple(f"{s}{e}" for e in ("4", "3end") for s in stems)
    return out


BVH_CANDIDATES: dict[str, tuple[str, ...]] = _bvh_candidates()


def bvh_names(names: Sequence[str]) -> tuple[str, ...]:
    """A BVH skeleton's joint names in the layouts' vocabulary (:data:`BVH_CANDIDATES`);
    joints the product does not use keep their own name, prefixed ``bvh:``."""
    keys = {_bvh_key(n): i for i, n in enumerate(names)}
    out = [f"bvh:{n}" for n in names]
    for product, candidates in BVH_CANDIDATES.items():
        i = next((keys[c] for c in candidates if c in keys), None)
        if i is not None and out[i].startswith("bvh:"):
            out[i] = product
    return tuple(out)
