"""Finger-bending features of 21-landmark hands (OpenPose order), for handshape states.

Every feature is an angle [rad] or a length ratio, so it does not change with hand size,
wrist rotation, camera placement or the side of the hand (a mirrored hand gives the same
features): the palm frame is rebuilt from the landmarks of each frame and only unsigned
out-of-plane magnitudes are used, so a tracker that swaps handedness, and therefore the
palm normal, changes nothing.

Features (:data:`FEATURE_NAMES`), per hand and frame:

- ``<finger>_flexion`` (index, middle, ring, little): MCP + PIP + DIP flexion, the MCP
  angle measured from the palm's distal axis (so a straight finger reads ~0 whatever its
  metacarpal's direction) and PIP/DIP between consecutive phalanges; 0 = straight,
  ~4 rad = curled into a fist;
- ``thumb_flexion``: MCP + IP flexion of the thumb;
- ``thumb_opposition``: elevation of the thumb (MCP -> tip) out of the palm plane;
- ``thumb_abduction``: in-plane angle between the thumb metacarpal and the palm's distal
  axis (a thumbs-up and an open hand abduct it; a thumb across the palm does not);
- ``thumb_index_gap``: thumb tip to index MCP distance over the palm length (a thumb
  wrapped over the fingers or tucked across the palm is close, an extended thumb far);
- ``finger_spread``: angle between the index and little proximal phalanges.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

from retarget_framework.geometry import unit
from retarget_framework.types import (
    HAND_INDEX,
    HAND_LITTLE,
    HAND_MIDDLE,
    HAND_RING,
    HAND_THUMB,
    HAND_WRIST,
    N_HAND_LANDMARKS,
    BoolArray,
    FloatArray,
)

FINGERS: tuple[str, ...] = ("index", "middle", "ring", "little")
FINGER_LANDMARKS: tuple[tuple[int, ...], ...] = (HAND_INDEX, HAND_MIDDLE, HAND_RING, HAND_LITTLE)
FEATURE_NAMES: tuple[str, ...] = (
    *(f"{f}_flexion" for f in FINGERS),
    "thumb_flexion",
    "thumb_opposition",
    "thumb_abduction",
    "thumb_index_gap",
    "finger_spread",
)
N_FEATURES = len(FEATURE_NAMES)

# Below this palm length or bone length the hand is degenerate (a collapsed detection):
# its features are undefined and its confidence is 0 [m].
MIN_SEGMENT_M = 1e-4
# Directions of hand segments: NaN where a segment is shorter than MIN_SEGMENT_M (no
# direction; the frame is then unusable).
_direction = functools.partial(unit, min_norm=MIN_SEGMENT_M, undefined=np.nan)
# Relative bone-length deviation from the hand's own median at which the confidence has
# dropped to exp(-1/2): a reconstructed hand whose phalanges stretch by a quarter is not
# a hand pose the classifier should trust.
BONE_LENGTH_SIGMA = 0.25

# The 20 bones (parent, child) of the OpenPose hand.
BONES: tuple[tuple[int, int], ...] = tuple(
    (HAND_WRIST if k == 0 else chain[k - 1], chain[k])
    for chain in (HAND_THUMB, *FINGER_LANDMARKS)
    for k in range(4)
)


class HandFeatures(NamedTuple):
    """Features of a sequence of hands."""

    values: FloatArray  # (T, H, F) in FEATURE_NAMES order [rad or ratio]
    confidence: FloatArray  # (T, H) in [0, 1]; 0 where the hand is unseen or degenerate


def _angle(a: FloatArray, b: FloatArray) -> FloatArray:
    """Unsigned angle (...) [rad] between vectors (..., 3); atan2 form, exact near 0 and pi."""
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    return np.arctan2(cross, np.sum(a * b, axis=-1))


def palm_axes(landmarks: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Distal, lateral and normal unit axes (..., 3) of hands (..., 21, 3).

    Distal: wrist -> middle MCP; lateral: index MCP -> little MCP made orthogonal to it;
    normal: their cross product (palmar for a right hand, dorsal for a left one; the
    features only use its magnitude).
    """
    distal = _direction(landmarks[..., HAND_MIDDLE[0], :] - landmarks[..., HAND_WRIST, :])
    across = landmarks[..., HAND_LITTLE[0], :] - landmarks[..., HAND_INDEX[0], :]
    lateral = _direction(across - np.sum(across * distal, axis=-1, keepdims=True) * distal)
    return distal, lateral, np.asarray(np.cross(distal, lateral), dtype=np.float64)


def hand_features(landmarks: FloatArray, valid: BoolArray | None = None) -> HandFeatures:
    """Features and confidences of hands (T, H, 21, 3) [m] (any frame, any scale).

    Args:
        landmarks: (T, H, 21, 3) hand landmarks in OpenPose order.
        valid: (T, H) the hand was seen (or repaired) in that frame; default all.
    """
    landmarks = np.asarray(landmarks, dtype=np.float64)
    if landmarks.ndim != 4 or landmarks.shape[2:] != (N_HAND_LANDMARKS, 3):
        raise ValueError(f"hands must have shape (T, H, 21, 3), got {landmarks.shape}")
    T, H = landmarks.shape[:2]
    seen = np.ones((T, H), dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    finite = np.all(np.isfinite(landmarks), axis=(2, 3))
    x = np.where(finite[..., None, None], landmarks, 0.0)
    distal, lateral, normal = palm_axes(x)
    wrist = x[..., HAND_WRIST, :]
    palm_length = np.linalg.norm(x[..., HAND_MIDDLE[0], :] - wrist, axis=-1)  # (T, H) [m]

    def in_plane(v: FloatArray) -> FloatArray:
        """Signed in-plane angle of (..., 3) vectors from the distal axis toward lateral."""
        return np.arctan2(np.sum(v * lateral, axis=-1), np.sum(v * distal, axis=-1))

    out = np.empty((T, H, N_FEATURES))
    for f, ids in enumerate(FINGER_LANDMARKS):
        p = [x[..., i, :] for i in ids]  # MCP, PIP, DIP, tip
        bones = [p[1] - p[0], p[2] - p[1], p[3] - p[2]]
        out[..., f] = (
            _angle(distal, bones[0]) + _angle(bones[0], bones[1]) + _angle(bones[1], bones[2])
        )
    t = [x[..., i, :] for i in HAND_THUMB]  # CMC, MCP, IP, tip
    metacarpal, proximal, distal_phalanx = t[1] - t[0], t[2] - t[1], t[3] - t[2]
    out[..., 4] = _angle(metacarpal, proximal) + _angle(proximal, distal_phalanx)
    ray = t[3] - t[1]
    out[..., 5] = np.arctan2(
        np.abs(np.sum(ray * normal, axis=-1)),
        np.linalg.norm(ray - np.sum(ray * normal, axis=-1, keepdims=True) * normal, axis=-1),
    )
    # The thumb sits on the radial (index, -lateral) side: abduction grows toward -lateral.
    out[..., 6] = -in_plane(metacarpal)
    gap = np.linalg.norm(t[3] - x[..., HAND_INDEX[0], :], axis=-1)
    out[..., 7] = gap / np.maximum(palm_length, MIN_SEGMENT_M)
    # 3D angle between the proximal phalanges: defined whether the fingers are extended or
    # curled (an in-plane angle is not: a finger flexed 90 degrees has no in-plane direction).
    out[..., 8] = _angle(
        x[..., HAND_LITTLE[1], :] - x[..., HAND_LITTLE[0], :],
        x[..., HAND_INDEX[1], :] - x[..., HAND_INDEX[0], :],
    )

    lengths = np.stack([np.linalg.norm(x[..., c, :] - x[..., p, :], axis=-1) for p, c in BONES], -1)
    usable = seen & finite & (palm_length > MIN_SEGMENT_M) & np.all(lengths > MIN_SEGMENT_M, -1)
    confidence = np.zeros((T, H))
    for h in range(H):
        if not usable[:, h].any():
            continue
        median = np.median(lengths[usable[:, h], h], axis=0)  # (20,) the hand's own bones
        deviation = np.max(np.abs(lengths[:, h] / median - 1.0), axis=-1)
        confidence[:, h] = np.exp(-0.5 * (deviation / BONE_LENGTH_SIGMA) ** 2)
    confidence[~usable] = 0.0
    out[~usable] = 0.0  # defined but meaningless; the zero confidence says so
    return HandFeatures(values=out, confidence=confidence)
