"""Synthetic pose-format files written from the demo's true 3D motion through its camera:
exact inputs with known answers for the ``pose_file`` reader and the 2D lift."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
from pose_format import Pose
from pose_format.numpy import NumPyPoseBody
from pose_format.pose_header import PoseHeader, PoseHeaderComponent, PoseHeaderDimensions

from retarget_framework.geometry import project
from retarget_framework.types import BODY_KEYPOINTS, HumanMotion
from retarget_plugins.observers.demo import IMAGE_SIZE, DemoObserver
from retarget_plugins.observers.mediapipe_layout import POSE33_NAMES

# COCO-WholeBody's 23 body points (MMPose order) and the names of our keypoints in it.
COCO_BODY = (
    "nose",
    "left_eye",
    "right_eye",
    "left_ear",
    "right_ear",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
    "left_big_toe",
    "left_small_toe",
    "left_heel",
    "right_big_toe",
    "right_small_toe",
    "right_heel",
)
_POSE33 = {name: i for i, name in enumerate(POSE33_NAMES)}


class DemoTruth(NamedTuple):
    """A demo sequence's true geometry in the demo camera."""

    motion: HumanMotion  # the true motion (camera [m])
    body_3d: np.ndarray  # (T, K, 3) BODY_KEYPOINTS, camera [m]
    K: np.ndarray  # (3, 3) [px]
    fps: float


def demo_truth(sequence: str) -> DemoTruth:
    obs = DemoObserver(sequence=sequence, perception="exact").observe(sequence)
    assert obs.truth is not None and obs.init_body_3d is not None
    return DemoTruth(obs.truth.motion, obs.init_body_3d, obs.intrinsics, obs.fps)


def _component(name: str, points: list[str] | tuple[str, ...], fmt: str) -> PoseHeaderComponent:
    return PoseHeaderComponent(name, list(points), [], [(255, 255, 255)], fmt)


def _write(path: Path, comps: list[PoseHeaderComponent], data: np.ndarray, conf: np.ndarray,
           fps: float, image_size: tuple[int, int]) -> Path:  # fmt: skip
    w, h = image_size
    header = PoseHeader(0.1, PoseHeaderDimensions(w, h, 1), comps)
    mask = np.broadcast_to((conf <= 0)[..., None], data.shape)
    body = NumPyPoseBody(fps, np.ma.masked_array(data.astype(np.float32), mask=mask),
                         conf.astype(np.float32))  # fmt: skip
    with path.open("wb") as f:
        Pose(header, body).write(f)
    return path


def write_holistic(
    path: Path,
    truth: DemoTruth,
    image_size: tuple[int, int] = IMAGE_SIZE,
    rotate: bool = False,
) -> Path:
    """A Holistic file (POSE 33, both hands, POSE_WORLD_LANDMARKS) of the true motion.

    Pixels are the exact projections; a hand's z is its landmarks' depth relative to the
    wrist on MediaPipe's x scale at the wrist's depth (``ΔZ · f / (Z_wrist · W)``), so
    that the reader's conversion recovers ``ΔZ`` exactly; the world landmarks are the
    true 3D points relative to the hip centre (camera-aligned axes, metres).
    ``image_size`` is the header's (a smaller height crops the person at the waist);
    ``rotate`` turns the pixels by 90° and swaps the header's width and height (a
    portrait recording stored landscape), and turns the world landmarks with the image
    (MediaPipe's are aligned with the image it was given).
    """
    motion, body, K = truth.motion, truth.body_3d, truth.K
    T = body.shape[0]
    W = IMAGE_SIZE[0]
    hips = 0.5 * (
        body[:, BODY_KEYPOINTS.index("left_hip")] + body[:, BODY_KEYPOINTS.index("right_hip")]
    )
    n = 33 + 21 + 21 + 33
    data = np.zeros((T, 1, n, 3))
    conf = np.zeros((T, 1, n))
    for k, name in enumerate(BODY_KEYPOINTS):
        if name == "neck":
            continue
        i = _POSE33[name.upper()]
        data[:, 0, i, :2] = project(body[:, k], K)
        data[:, 0, 75 + i] = body[:, k] - hips
        conf[:, 0, [i, 75 + i]] = 1.0
    for side in range(2):
        hand = motion.hands[:, side]
        start = 33 + 21 * side
        data[:, 0, start : start + 21, :2] = project(hand, K)
        rel = (hand[..., 2] - hand[:, :1, 2]) * K[0, 0] / (hand[:, :1, 2] * W)
        data[:, 0, start : start + 21, 2] = rel
        conf[:, 0, start : start + 21] = 1.0
    if rotate:
        x, y = data[..., :75, 0].copy(), data[..., :75, 1].copy()
        data[..., :75, 0], data[..., :75, 1] = image_size[1] - y, x
        wx, wy = data[..., 75:, 0].copy(), data[..., 75:, 1].copy()
        data[..., 75:, 0], data[..., 75:, 1] = -wy, wx
        data[..., 33:75, 2] *= W / image_size[1]  # the hand depth is on the stored width
        image_size = (image_size[1], image_size[0])
    hand_names = [f"H{i}" for i in range(21)]
    comps = [
        _component("POSE_LANDMARKS", POSE33_NAMES, "XYZC"),
        _component("LEFT_HAND_LANDMARKS", hand_names, "XYZC"),
        _component("RIGHT_HAND_LANDMARKS", hand_names, "XYZC"),
        _component("POSE_WORLD_LANDMARKS", POSE33_NAMES, "XYZC"),
    ]
    return _write(path, comps, data, conf, truth.fps, image_size)


def write_wholebody(path: Path, truth: DemoTruth, confidence: float = 0.9) -> Path:
    """A COCO-WholeBody (MMPose) file of the true motion: BODY 23, FACE 68, LEFT_HAND and
    RIGHT_HAND 21, XYC. Points the demo has no truth for have confidence 0."""
    motion, body, K = truth.motion, truth.body_3d, truth.K
    T = body.shape[0]
    n = 23 + 68 + 21 + 21
    data = np.zeros((T, 1, n, 2))
    conf = np.zeros((T, 1, n))
    for k, name in enumerate(BODY_KEYPOINTS):
        if name in COCO_BODY:
            i = COCO_BODY.index(name)
            data[:, 0, i] = project(body[:, k], K)
            conf[:, 0, i] = confidence
    for side in range(2):
        start = 23 + 68 + 21 * side
        data[:, 0, start : start + 21] = project(motion.hands[:, side], K)
        conf[:, 0, start : start + 21] = confidence
    comps = [
        _component("BODY", COCO_BODY, "XYC"),
        _component("FACE", [f"face-{i}" for i in range(68)], "XYC"),
        _component("LEFT_HAND", [f"left_hand_{i}" for i in range(21)], "XYC"),
        _component("RIGHT_HAND", [f"right_hand_{i}" for i in range(21)], "XYC"),
    ]
    return _write(path, comps, data, conf, truth.fps, IMAGE_SIZE)
