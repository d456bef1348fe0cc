"""Landmark layouts of MediaPipe (Pose 33, Hands 21), OpenPose (BODY_25, hand 21) and
COCO-WholeBody (MMPose: body 23, hands 21), mapped into the project's
:data:`~retarget_framework.types.BODY_KEYPOINTS`.

Hands need no map: MediaPipe Hands, MediaPipe Holistic, OpenPose and COCO-WholeBody all
give 21 hand landmarks in the OpenPose order the project uses (wrist, then thumb, index,
middle, ring, little, base to tip) — by position: OpenPose exports in pose-format files
label them with shifted anatomical names. Bodies are mapped **by landmark name**, so the
same code serves the full MediaPipe Pose layout, the reduced 8-point layout of older
``.pose`` files, OpenPose's BODY_25 and COCO's 17 body points (the first 17 of
COCO-WholeBody's 23); the neck, which MediaPipe and COCO lack, is the shoulder midpoint.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from retarget_framework.types import BODY_KEYPOINTS, N_BODY, FloatArray

# mediapipe.solutions.pose.PoseLandmark, in index order (the .pose files use these names).
POSE33_NAMES: tuple[str, ...] = (
    "NOSE",
    "LEFT_EYE_INNER",
    "LEFT_EYE",
    "LEFT_EYE_OUTER",
    "RIGHT_EYE_INNER",
    "RIGHT_EYE",
    "RIGHT_EYE_OUTER",
    "LEFT_EAR",
    "RIGHT_EAR",
    "MOUTH_LEFT",
    "MOUTH_RIGHT",
    "LEFT_SHOULDER",
    "RIGHT_SHOULDER",
    "LEFT_ELBOW",
    "RIGHT_ELBOW",
    "LEFT_WRIST",
    "RIGHT_WRIST",
    "LEFT_PINKY",
    "RIGHT_PINKY",
    "LEFT_INDEX",
    "RIGHT_INDEX",
    "LEFT_THUMB",
    "RIGHT_THUMB",
    "LEFT_HIP",
    "RIGHT_HIP",
    "LEFT_KNEE",
    "RIGHT_KNEE",
    "LEFT_ANKLE",
    "RIGHT_ANKLE",
    "LEFT_HEEL",
    "RIGHT_HEEL",
    "LEFT_FOOT_INDEX",
    "RIGHT_FOOT_INDEX",
)
N_POSE33 = len(POSE33_NAMES)

# Names each canonical keypoint goes by in the layouts we read (MediaPipe, OpenPose BODY_25,
# COCO / COCO-WholeBody). All name the person's anatomical sides.
_ALIASES: dict[str, tuple[str, ...]] = {
    "nose": ("NOSE", "Nose", "nose"),
    "neck": ("Neck",),
    "left_shoulder": ("LEFT_SHOULDER", "LShoulder", "left_shoulder"),
    "right_shoulder": ("RIGHT_SHOULDER", "RShoulder", "right_shoulder"),
    "left_elbow": ("LEFT_ELBOW", "LElbow", "left_elbow"),
    "right_elbow": ("RIGHT_ELBOW", "RElbow", "right_elbow"),
    "left_wrist": ("LEFT_WRIST", "LWrist", "left_wrist"),
    "right_wrist": ("RIGHT_WRIST", "RWrist", "right_wrist"),
    "left_hip": ("LEFT_HIP", "LHip", "left_hip"),
    "right_hip": ("RIGHT_HIP", "RHip", "right_hip"),
}
_NECK = BODY_KEYPOINTS.index("neck")
_L_SHOULDER = BODY_KEYPOINTS.index("left_shoulder")
_R_SHOULDER = BODY_KEYPOINTS.index("right_shoulder")


def body_index_map(names: Sequence[str]) -> list[int | None]:
    """For each of :data:`BODY_KEYPOINTS`, its index in a layout with these point names
    (``None`` when the layout lacks it)."""
    where = {name: i for i, name in enumerate(names)}
    out: list[int | None] = []
    for key in BODY_KEYPOINTS:
        out.append(next((where[a] for a in _ALIASES[key] if a in where), None))
    return out


def map_body(
    points: FloatArray, conf: FloatArray, index_map: Sequence[int | None]
) -> tuple[FloatArray, FloatArray]:
    """Gather a layout's (..., P, D) points and (..., P) confidences into (..., K, D), (..., K).

    Keypoints the layout lacks are NaN with confidence 0, except the neck, which is the
    shoulder midpoint (confidence = the smaller shoulder confidence) when both exist.
    """
    lead = points.shape[:-2]
    out = np.full((*lead, N_BODY, points.shape[-1]), np.nan)
    out_conf = np.zeros((*lead, N_BODY))
    for k, src in enumerate(index_map):
        if src is not None:
            out[..., k, :] = points[..., src, :]
            out_conf[..., k] = conf[..., src]
    if index_map[_NECK] is None and None not in (index_map[_L_SHOULDER], index_map[_R_SHOULDER]):
        out[..., _NECK, :] = 0.5 * (out[..., _L_SHOULDER, :] + out[..., _R_SHOULDER, :])
        out_conf[..., _NECK] = np.minimum(out_conf[..., _L_SHOULDER], out_conf[..., _R_SHOULDER])
    return out, out_conf


POSE33_TO_BODY: list[int | None] = body_index_map(POSE33_NAMES)

# MediaPipe Pose landmarks per side (0 = left, 1 = right) used to find the hand's region.
POSE33_WRIST = (15, 16)
POSE33_ELBOW = (13, 14)
