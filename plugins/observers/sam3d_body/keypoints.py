"""The MHR70 2D keypoints of SAM 3D Body outputs in the project's body and hand layouts."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from retarget_framework.types import N_BODY, N_HAND_LANDMARKS, N_HANDS, FloatArray
from retarget_plugins.observers.mhr70 import N_MHR70, body_from_mhr70, hands_from_mhr70
from retarget_plugins.observers.sam3d_body.camera import reprojection_error_px
from retarget_plugins.observers.sam3d_body.reader import PersonFrames

__all__ = ["Keypoints2d", "keypoint_observations"]

REPROJECTION_NOTE_PX = 2.0  # median |projected kp3d - pred_keypoints_2d| worth a note [px]


class Keypoints2d(NamedTuple):
    """MHR70 image keypoints in the project's layouts (fields of :class:`Observations`)."""

    body_2d: FloatArray  # (T, K, 2) [px]
    body_2d_conf: FloatArray  # (T, K)
    hand_2d: FloatArray  # (T, H, 21, 2) [px]
    hand_2d_conf: FloatArray  # (T, H, 21)
    notes: list[str]


def keypoint_observations(frames: PersonFrames, K: FloatArray) -> Keypoints2d:
    """MHR70 2D keypoints mapped to the body and hand layouts; confidence 1 on valid frames
    (SAM 3D Body gives none), 0 elsewhere. A note flags keypoints that disagree with the
    projection of the 3D ones through ``K`` (a wrong focal length or image size)."""
    valid = frames.valid
    T = frames.frames
    pixels = frames.stack("pred_keypoints_2d", (N_MHR70, 2))
    assert pixels is not None
    conf = valid.astype(np.float64)
    notes: list[str] = []
    median = float(np.median(reprojection_error_px(frames, K)[valid]))
    if median > REPROJECTION_NOTE_PX:
        notes.append(
            f"pred_keypoints_2d differ from the projection of pred_keypoints_3d + pred_cam_t "
            f"by {median:.1f} px (median): the focal length or image size may be wrong"
        )
    return Keypoints2d(
        body_2d=body_from_mhr70(pixels),
        body_2d_conf=np.broadcast_to(conf[:, None], (T, N_BODY)).copy(),
        hand_2d=hands_from_mhr70(pixels),
        hand_2d_conf=np.broadcast_to(conf[:, None, None], (T, N_HANDS, N_HAND_LANDMARKS)).copy(),
        notes=notes,
    )
