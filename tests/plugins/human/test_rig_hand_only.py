"""The rig's initialisation without a body in any frame (a hand close-up): relaxed arms
from the framewise reconstruction, the arm of a seen hand holding it where it is."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from retarget_framework.errors import InputError
from retarget_framework.geometry import project
from retarget_framework.robot_yaml import UrdfRobot
from retarget_framework.types import BODY_KEYPOINTS, LEFT, RIGHT, Observations
from retarget_plugins.human.rig.hand_only import HAND_ONLY_UPPER_ARM_CAMERA, hand_only_landmarks
from retarget_plugins.human.rig.model import RigHumanModel
from retarget_plugins.observers.demo import DemoObserver
from retarget_plugins.reconstruction.framewise import RELAXED_ARM_BODY
from retarget_plugins.reconstruction.unified.reconstructor import Unified
from retarget_plugins.robots.haier_s01 import ROBOT_FILE
from retarget_plugins.targets.geometry import RelativeGeometry

KP = {name: i for i, name in enumerate(BODY_KEYPOINTS)}


def _hand_only(sequence: str = "good") -> Observations:
    """The demo's right hand alone, as the video observer gives a hand close-up: no body
    (NaN frame-wise 3D, zero-confidence 2D), the tracker's 2D and wrist-local 3D hand."""
    obs = DemoObserver(sequence=sequence, perception="exact").observe(sequence)
    assert obs.truth is not None and obs.hand_2d_conf is not None
    T = obs.frames
    hands = obs.truth.motion.hands
    hand_2d = project(hands, obs.intrinsics)
    hand_2d[:, LEFT] = np.nan
    hand_conf = obs.hand_2d_conf.copy()
    hand_conf[:, LEFT] = 0.0
    local = hands - hands[:, :, :1]
    local[:, LEFT] = np.nan
    local_conf = np.ones((T, 2))
    local_conf[:, LEFT] = 0.0
    return dataclasses.replace(
        obs,
        body_2d=np.full((T, len(BODY_KEYPOINTS), 2), np.nan),
        body_2d_conf=np.zeros((T, len(BODY_KEYPOINTS))),
        hand_2d=hand_2d,
        hand_2d_conf=hand_conf,
        hand_local_3d=local,
        hand_local_conf=local_conf,
        init_body_3d=np.full((T, len(BODY_KEYPOINTS), 3), np.nan),
        init_hand_3d=np.full((T, 2, 21, 3), np.nan),  # as unified's grafting leaves it
        truth=None,
    )


def test_the_seen_hands_arm_holds_it_where_the_image_shows_it() -> None:
    obs = _hand_only()
    body, hands = hand_only_landmarks(obs)
    assert np.isfinite(body[:, 1:8]).all() and np.isnan(body[:, [0, 8, 9]]).all()
    wrist = body[:, KP["right_wrist"]]
    # On the 2D wrist's ray (the hand reprojects where it was seen)...
    np.testing.assert_allclose(project(wrist, obs.intrinsics), obs.hand_2d[:, RIGHT, 0], atol=1e-9)
    # ...at one depth for the sequence: the median of the hand's size-implied depth (the
    # demo's hands are at 2.3-2.5 m).
    assert np.ptp(wrist[:, 2]) < 1e-9 and 2.0 < wrist[0, 2] < 2.8
    # The forearm continues the hand; the upper arm reaches toward the camera.
    local = obs.hand_local_3d[:, RIGHT]
    distal = local[:, 9] / np.linalg.norm(local[:, 9], axis=-1, keepdims=True)
    forearm = wrist - body[:, KP["right_elbow"]]
    cos = np.sum(forearm * distal, axis=-1) / np.linalg.norm(forearm, axis=-1)
    assert np.median(cos) > 0.99
    upper = body[:, KP["right_elbow"]] - body[:, KP["right_shoulder"]]
    assert np.all(np.sum(upper * HAND_ONLY_UPPER_ARM_CAMERA, axis=-1) > 0)
    lengths = (
        np.linalg.norm(RELAXED_ARM_BODY[3] - RELAXED_ARM_BODY[1]),
        np.linalg.norm(RELAXED_ARM_BODY[5] - RELAXED_ARM_BODY[3]),
    )
    np.testing.assert_allclose(np.linalg.norm(upper, axis=-1), lengths[0])
    np.testing.assert_allclose(np.linalg.norm(forearm, axis=-1), lengths[1])
    # The other arm hangs relaxed, as framewise holds it.
    mid = 0.5 * (body[:, KP["left_shoulder"]] + body[:, KP["right_shoulder"]])
    for k, row in (("left_shoulder", 0), ("left_elbow", 2), ("left_wrist", 4)):
        np.testing.assert_allclose(
            body[:, KP[k]] - mid, np.broadcast_to(RELAXED_ARM_BODY[row], mid.shape), atol=1e-12
        )
    # Hands: the seen one at its arm's wrist with its own shape, the other absent.
    np.testing.assert_allclose(hands[:, RIGHT] - wrist[:, None], local, atol=1e-12)
    assert np.isnan(hands[:, LEFT]).all()


def test_frames_without_the_hand_hold_the_nearest_arm() -> None:
    obs = _hand_only()
    valid = obs.valid.copy()
    valid[10:15] = False
    body, hands = hand_only_landmarks(dataclasses.replace(obs, valid=valid))
    np.testing.assert_allclose(body[10:13], np.broadcast_to(body[9], body[10:13].shape))
    np.testing.assert_allclose(body[13:15], np.broadcast_to(body[15], body[13:15].shape))
    assert np.isnan(hands[10:15]).all()


def test_no_hand_either_fails_clearly() -> None:
    obs = _hand_only()
    blind = dataclasses.replace(
        obs, hand_local_conf=np.zeros_like(obs.hand_local_conf), valid=np.zeros_like(obs.valid)
    )
    with pytest.raises(InputError, match="no hand was seen either"):
        hand_only_landmarks(blind)


def test_unified_reconstructs_a_hand_close_up() -> None:
    """The default reconstruction runs on hand-only observations (it refused them with
    'fit_to_landmarks: no valid frame has finite shoulders, elbows and wrists'), and fits
    the seen hand's shape: wrist-local landmarks within a few millimetres of the truth."""
    obs = _hand_only("good")
    motion = Unified(human=RigHumanModel()).reconstruct(obs)
    local = motion.hands[:, RIGHT] - motion.hands[:, RIGHT, :1]
    err_mm = 1000 * np.linalg.norm(local - obs.hand_local_3d[:, RIGHT], axis=-1)
    assert np.isfinite(motion.shoulders).all() and np.median(err_mm) < 5.0
    # The left arm, without evidence in any frame, keeps its initialisation (relaxed: 10°
    # of elbow flexion) exactly; before, the temporal terms passed the camera increments'
    # motion on to it and turned its forearm up to 31° from the vertical.
    np.testing.assert_allclose(np.ptp(motion.params["arms"][:, LEFT], axis=0), 0.0, atol=1e-12)
    forearm = motion.wrists[:, LEFT] - motion.elbows[:, LEFT]
    down = forearm[:, 1] / np.linalg.norm(forearm, axis=-1)
    assert np.all(down > np.cos(np.radians(15.0)))
    # No frame has an observed body: the motion says so, so no arm is retargeted (the
    # robot holds both arms at the reference) while the seen hand stays valid.
    assert not motion.valid.any() and motion.hand_valid[:, RIGHT].any()
    assert any("no body in any frame: arms held" in n for n in motion.notes)
    targets = RelativeGeometry().extract(motion, UrdfRobot(str(ROBOT_FILE)).kinematics)
    assert not targets.active.any()
