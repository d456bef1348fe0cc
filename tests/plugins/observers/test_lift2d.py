"""The 2D lift: lifted arms and hands against the demo's true 3D motion projected through
its camera, missing keypoints, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from retarget_framework.errors import InputError
from retarget_framework.geometry import project
from retarget_framework.types import BODY_KEYPOINTS, N_BODY
from retarget_plugins.observers.demo import SEQUENCES, DemoObserver
from retarget_plugins.observers.lift2d.body import lift_body
from retarget_plugins.observers.lift2d.geometry import MIN_KEYPOINT_CONF
from retarget_plugins.observers.lift2d.hands import hand_size_depth, lift_hands

KP = {name: i for i, name in enumerate(BODY_KEYPOINTS)}
# Exact 2D of the demo's true motion, the rig's average proportions (the demo's): what is
# left is the priors' pull on segments nearly perpendicular to their rays, where the
# length cannot tell the depth (measured over the 16 sequences: upper arm 2.1° mean, 2.8°
# worst sequence; forearm 4.2° mean, 6.2° worst), and the temporal smoothing of the
# keypoints. The bounds leave ~25 % headroom over those measurements.
UPPER_ARM_DEG_MEAN, UPPER_ARM_DEG_SEQ = 2.6, 3.5
FOREARM_DEG_MEAN, FOREARM_DEG_SEQ = 5.3, 7.5
# Hands (exact 2D, the lifted wrist's depth): the rigid palm's pose is over-determined by
# six keypoints (measured 0.10° mean, 0.65° worst sequence); finger depths come from the
# flexion priors where the phalanx is near the image plane (2.6 mm mean landmark error).
PALM_DEG_MEAN, PALM_DEG_SEQ = 0.3, 1.0
HAND_MM_MEAN = 3.5
# A person with a 10 % longer forearm and 5 % narrower shoulders than the prior: the
# proportion search adapts (measured upper arm 3.5°, forearm 4.6° mean).
PERTURBED_DEG_MEAN = 6.0


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


def _palm_frames(hands: np.ndarray) -> np.ndarray:
    x = hands[..., 9, :] - hands[..., 0, :]
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    y = hands[..., 5, :] - hands[..., 17, :]
    y -= np.sum(y * x, axis=-1, keepdims=True) * x
    y /= np.linalg.norm(y, axis=-1, keepdims=True)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def _lift_demo(observer: DemoObserver, sequence: str) -> dict[str, np.ndarray]:
    obs = observer.observe(sequence)
    assert obs.truth is not None and obs.init_body_3d is not None
    truth, K, T = obs.truth.motion, obs.intrinsics, obs.frames
    body_2d, hand_2d = project(obs.init_body_3d, K), project(truth.hands, K)
    present = np.ones((T, 2), dtype=bool)
    hand_conf = np.ones(hand_2d.shape[:3])
    depth = hand_size_depth(hand_2d, hand_conf, present, K)
    body = lift_body(body_2d, np.ones((T, N_BODY)), K, obs.fps, hand_depth_m=depth).body_3d
    wrists = body[:, [KP["left_wrist"], KP["right_wrist"]]]
    elbows = body[:, [KP["left_elbow"], KP["right_elbow"]]]
    shoulders = body[:, [KP["left_shoulder"], KP["right_shoulder"]]]
    forearm = (wrists - elbows) / np.linalg.norm(wrists - elbows, axis=-1, keepdims=True)
    hands = lift_hands(hand_2d, hand_conf, present, K, obs.fps, wrists[..., 2], forearm)
    palm_true, palm_lift = _palm_frames(truth.hands), _palm_frames(hands.local_3d)
    cos = np.trace(np.einsum("...ji,...jk->...ik", palm_lift, palm_true), axis1=-2, axis2=-1) - 1
    true_local = truth.hands - truth.hands[:, :, :1]
    return {
        "upper": _angle_deg(elbows - shoulders, truth.elbows - truth.shoulders),
        "forearm": _angle_deg(wrists - elbows, truth.wrists - truth.elbows),
        "palm": np.degrees(np.arccos(np.clip(cos / 2, -1.0, 1.0))),
        "hand_mm": 1000 * np.linalg.norm(hands.local_3d - true_local, axis=-1),
        "body": body,
        "body_2d": body_2d,
        "K": K,
    }


@pytest.fixture(scope="module")
def demo_lifts() -> dict[str, dict[str, np.ndarray]]:
    observer = DemoObserver(perception="exact")
    return {name: _lift_demo(observer, name) for name in SEQUENCES}


# ------------------------------------------------------------------------ bad input


def test_bad_shapes_and_rates_raise_input_errors() -> None:
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    with pytest.raises(InputError, match="lift_body: body_2d"):
        lift_body(np.zeros((3, 5, 2)), np.ones((3, 5)), K, 30.0)
    with pytest.raises(InputError, match="fps"):
        lift_body(np.zeros((3, N_BODY, 2)), np.ones((3, N_BODY)), K, 0.0)
    with pytest.raises(InputError, match="lift_hands: hand_2d"):
        lift_hands(np.zeros((3, 2, 20, 2)), np.ones((3, 2, 20)), np.ones((3, 2), bool), K, 30.0,
                   np.ones((3, 2)), np.ones((3, 2, 3)))  # fmt: skip


# ---------------------------------------------------------------- against the truth


def test_lifted_arms_match_the_demo_truth(demo_lifts: dict) -> None:
    upper = np.array([v["upper"].mean() for v in demo_lifts.values()])
    forearm = np.array([v["forearm"].mean() for v in demo_lifts.values()])
    assert upper.mean() <= UPPER_ARM_DEG_MEAN and upper.max() <= UPPER_ARM_DEG_SEQ
    assert forearm.mean() <= FOREARM_DEG_MEAN and forearm.max() <= FOREARM_DEG_SEQ


def test_lifted_hands_match_the_demo_truth(demo_lifts: dict) -> None:
    palm = np.array([v["palm"].mean() for v in demo_lifts.values()])
    assert palm.mean() <= PALM_DEG_MEAN and palm.max() <= PALM_DEG_SEQ
    assert np.mean([v["hand_mm"].mean() for v in demo_lifts.values()]) <= HAND_MM_MEAN


def test_lifted_points_lie_on_their_keypoints_rays(demo_lifts: dict) -> None:
    """Every lifted point reprojects onto its keypoint, smoothed over 2 frames: exact for
    the slow frames, a few pixels in the fastest."""
    for v in demo_lifts.values():
        err = np.linalg.norm(project(v["body"], v["K"]) - v["body_2d"], axis=-1)
        assert np.median(err) < 0.1 and err.max() < 10.0


def test_other_proportions_are_adapted_to() -> None:
    from retarget_plugins.observers.demo.skeleton import BodyDimensions

    observer = DemoObserver(perception="exact")
    observer.dims = BodyDimensions(forearm=0.275, shoulder_width=0.36)
    errors = [_lift_demo(observer, name) for name in ("person", "name", "grasp_right_mid")]
    assert np.mean([e["upper"].mean() for e in errors]) <= PERTURBED_DEG_MEAN
    assert np.mean([e["forearm"].mean() for e in errors]) <= PERTURBED_DEG_MEAN


# -------------------------------------------------------------- missing keypoints


def _person_2d() -> tuple[np.ndarray, np.ndarray, float]:
    obs = DemoObserver(sequence="work", perception="exact").observe("work")
    assert obs.init_body_3d is not None
    return project(obs.init_body_3d, obs.intrinsics), obs.intrinsics, obs.fps


def test_missing_wrists_are_bridged_and_an_unseen_arm_hangs() -> None:
    body_2d, K, fps = _person_2d()
    conf = np.ones(body_2d.shape[:2])
    conf[20:30, KP["left_wrist"]] = 0.0  # a gap
    conf[:, KP["right_elbow"]] = conf[:, KP["right_wrist"]] = MIN_KEYPOINT_CONF / 2  # never
    lifted = lift_body(body_2d, conf, K, fps)
    arms = [KP[n] for n in ("left_elbow", "left_wrist", "right_elbow", "right_wrist")]
    assert np.isfinite(lifted.body_3d[:, arms]).all()
    assert any("left arm bridged over 10 frame(s)" in n for n in lifted.notes)
    assert any("right arm never seen" in n for n in lifted.notes)
    # The unseen arm hangs: its wrist below its elbow below its shoulder, by the lengths.
    b = lifted.body_3d
    sh, el, wr = b[:, KP["right_shoulder"]], b[:, KP["right_elbow"]], b[:, KP["right_wrist"]]
    assert np.all(el[:, 1] > sh[:, 1]) and np.all(wr[:, 1] > el[:, 1])  # image y is down
    np.testing.assert_allclose(np.linalg.norm(el - sh, axis=-1), lifted.lengths_m["upper_arm"])


def test_frames_without_shoulders_have_no_body() -> None:
    body_2d, K, fps = _person_2d()
    conf = np.ones(body_2d.shape[:2])
    conf[:5, KP["left_shoulder"]] = 0.0
    lifted = lift_body(body_2d, conf, K, fps)
    assert np.isnan(lifted.body_3d[:5]).all() and np.isfinite(lifted.body_3d[5:, 2:8]).all()
    nobody = lift_body(body_2d, np.zeros_like(conf), K, fps)
    assert np.isnan(nobody.body_3d).all() and "no frame shows both shoulders" in nobody.notes[0]


def test_hand_size_depth_of_an_average_hand_is_its_depth() -> None:
    """The demo's hands have the rig's average proportions: the palm's unshortened size
    gives the wrist's depth at any tilt, to the palm's own extent (its centroid lies ~5 cm
    from the wrist, 2 % of the demo's 2.5 m) and perspective."""
    obs = DemoObserver(sequence="can", perception="exact").observe("can")
    assert obs.truth is not None
    hands = obs.truth.motion.hands
    hand_2d = project(hands, obs.intrinsics)
    T = obs.frames
    depth = hand_size_depth(
        hand_2d, np.ones(hand_2d.shape[:3]), np.ones((T, 2), bool), obs.intrinsics
    )
    rel = np.abs(depth - hands[:, :, 0, 2]) / hands[:, :, 0, 2]
    assert np.median(rel) < 0.045 and rel.max() < 0.1
    absent = hand_size_depth(
        hand_2d, np.zeros(hand_2d.shape[:3]), np.ones((T, 2), bool), obs.intrinsics
    )
    assert np.isnan(absent).all()
