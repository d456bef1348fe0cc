"""The MHR70 keypoint layout (SAM 3D Body, SAM-Body4D) and its maps to the project's layouts.

Source: ``sam-3d-body: sam_3d_body/metadata/mhr70.py`` (see ``reference/formats.md`` §1.6).
MHR70 names the person's anatomical sides. Each hand is stored tip → DIP → PIP → MCP per
finger (thumb: tip, IP, MCP, CMC), thumb to pinky, wrist last: right 21-41, left 42-62.
"""

from __future__ import annotations

import numpy as np

from retarget_framework.types import BODY_KEYPOINTS, N_HAND_LANDMARKS, IntArray

__all__ = [
    "BODY_FROM_MHR70",
    "HAND_FROM_MHR70",
    "MHR70_NAMES",
    "N_MHR70",
    "body_from_mhr70",
    "hands_from_mhr70",
]

_FINGERS = ("thumb", "index", "middle", "ring", "pinky")
_JOINTS = ("tip", "first-joint", "second-joint", "third-joint")


def _hand_names(side: str) -> list[str]:
    names = [f"{side}-{finger}-{joint}" for finger in _FINGERS for joint in _JOINTS]
    return [*names, f"{side}-wrist"]


MHR70_NAMES: tuple[str, ...] = (
    "nose",
    "left-eye",
    "right-eye",
    "left-ear",
    "right-ear",
    "left-shoulder",
    "right-shoulder",
    "left-elbow",
    "right-elbow",
    "left-hip",
    "right-hip",
    "left-knee",
    "right-knee",
    "left-ankle",
    "right-ankle",
    "left-big-toe-tip",
    "left-small-toe-tip",
    "left-heel",
    "right-big-toe-tip",
    "right-small-toe-tip",
    "right-heel",
    *_hand_names("right"),
    *_hand_names("left"),
    "left-olecranon",
    "right-olecranon",
    "left-cubital-fossa",
    "right-cubital-fossa",
    "left-acromion",
    "right-acromion",
    "neck",
)
N_MHR70 = len(MHR70_NAMES)
_INDEX = {name: i for i, name in enumerate(MHR70_NAMES)}

# BODY_KEYPOINTS (types.py) -> MHR70 index. MHR70 has every one of them, so no canonical
# keypoint is left unobserved by an MHR70 source.
BODY_FROM_MHR70: IntArray = np.array(
    [_INDEX[name.replace("_", "-")] for name in BODY_KEYPOINTS], dtype=np.int64
)


def _openpose_hand(side: str) -> list[int]:
    # OpenPose: wrist, then per finger base -> tip. MHR70's "third joint" is the base
    # (thumb CMC→OpenPose 1, finger MCP→5/9/13/17), the tip is last.
    order = [_INDEX[f"{side}-wrist"]]
    for finger in _FINGERS:
        order += [_INDEX[f"{side}-{finger}-{joint}"] for joint in reversed(_JOINTS)]
    return order


# (H=2, 21) MHR70 indices in OpenPose order; row 0 = left hand, row 1 = right hand.
HAND_FROM_MHR70: IntArray = np.array(
    [_openpose_hand("left"), _openpose_hand("right")], dtype=np.int64
)
assert HAND_FROM_MHR70.shape == (2, N_HAND_LANDMARKS)


def body_from_mhr70(points: np.ndarray) -> np.ndarray:
    """(..., 70, D) MHR70 points -> (..., K, D) in :data:`BODY_KEYPOINTS` order."""
    return points[..., BODY_FROM_MHR70, :]


def hands_from_mhr70(points: np.ndarray) -> np.ndarray:
    """(..., 70, D) MHR70 points -> (..., 2, 21, D), left then right, OpenPose order."""
    return points[..., HAND_FROM_MHR70, :]
