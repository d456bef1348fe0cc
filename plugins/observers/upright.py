"""Rotated recordings: how many quarter turns bring the person upright, and the turn of
image points and camera-aligned vectors (shared by the pose-file and video observers).

A phone held sideways, or a video whose rotation flag was lost, stores the person with
their vertical along the image's x axis (or upside down). Every later stage assumes an
upright image: the 2D lift, the reconstruction's priors and the torso frame, which takes
the image's up where the hips are unseen. A quarter turn about the image centre is a roll
of the camera about its optical axis, so turning the keypoints (and the camera-aligned
3D landmarks about the depth axis) is exact. Only quarter turns: a recording's rotation
is one, and a person's lean or a tilted head is not corrected for.
"""

from __future__ import annotations

import numpy as np

from retarget_framework.types import BODY_KEYPOINTS, FloatArray

# The body's image "up" (hip centre -> shoulder centre, or shoulder centre -> nose) more
# than this far from the image's up...
ROTATED_AXIS_DEG = 45.0
# ...in more than this fraction of the frames where it is seen: a rotated recording.
ROTATED_FRAME_FRACTION = 0.5

_K = {name: i for i, name in enumerate(BODY_KEYPOINTS)}


def body_up_px(body_2d: FloatArray, seen: np.ndarray) -> FloatArray:
    """(T, 2) the body's upward direction in the image [px] from (T, K, 2) keypoints in
    :data:`~retarget_framework.types.BODY_KEYPOINTS` order and their (T, K) ``seen`` mask:
    hip centre -> shoulder centre, else shoulder centre -> nose; NaN where neither."""

    def both(*names: str) -> np.ndarray:
        return np.all([seen[:, _K[n]] for n in names], axis=0)

    shoulders = 0.5 * (body_2d[:, _K["left_shoulder"]] + body_2d[:, _K["right_shoulder"]])
    hips = 0.5 * (body_2d[:, _K["left_hip"]] + body_2d[:, _K["right_hip"]])
    torso = both("left_shoulder", "right_shoulder", "left_hip", "right_hip")
    head = both("left_shoulder", "right_shoulder", "nose")
    up = np.full((body_2d.shape[0], 2), np.nan)
    up[head] = (body_2d[:, _K["nose"]] - shoulders)[head]
    up[torso] = (shoulders - hips)[torso]
    return up


def upright_quarter_turns(body_2d: FloatArray, seen: np.ndarray) -> int:
    """Quarter turns k (0-3) of the recording: the body's up points k·90° clockwise from
    the image's up in most frames (0: upright, or too little evidence to say)."""
    up = body_up_px(body_2d, seen)
    has_up = np.isfinite(up).all(axis=1)
    if not has_up.any():
        return 0
    # 0 = image up, positive toward the image's +x; the circular mean of the frames.
    angles = np.arctan2(up[has_up, 0], -up[has_up, 1])
    mean = float(np.arctan2(np.sin(angles).mean(), np.cos(angles).mean()))
    k = int(np.round(mean / (np.pi / 2))) % 4
    off = np.abs(np.angle(np.exp(1j * (angles - k * np.pi / 2))))
    if k == 0 or (off < np.deg2rad(ROTATED_AXIS_DEG)).mean() <= ROTATED_FRAME_FRACTION:
        return 0
    return k


def turn_matrix(k: int) -> FloatArray:
    """(2, 2) the turn, in image axes (x right, y down), that brings a body whose up points
    k·90° clockwise from the image's up back upright (counter-clockwise by k·90°)."""
    theta = -k * np.pi / 2
    c, s = round(np.cos(theta)), round(np.sin(theta))
    return np.array([[c, -s], [s, c]], dtype=np.float64)


def turned_size(k: int, width: int, height: int) -> tuple[int, int]:
    """The image's (width, height) after k quarter turns (swapped for odd k)."""
    return (height, width) if k % 2 else (width, height)


def turn_px(px: FloatArray, k: int, width: int, height: int) -> FloatArray:
    """(..., 2) pixel coordinates of a width x height image after k quarter turns about
    its centre (NaN stays NaN)."""
    W, H = turned_size(k, width, height)
    centre_in = np.array([width, height], dtype=np.float64) / 2.0
    centre_out = np.array([W, H], dtype=np.float64) / 2.0
    return (np.asarray(px, dtype=np.float64) - centre_in) @ turn_matrix(k).T + centre_out


def turn_camera_xy(v: FloatArray, k: int) -> FloatArray:
    """(..., 3) camera-aligned vectors after the same turn (about the depth axis)."""
    out = np.array(v, dtype=np.float64, copy=True)
    out[..., :2] = out[..., :2] @ turn_matrix(k).T
    return out
