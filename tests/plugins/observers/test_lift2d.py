"""The 2D lift: its geometry on analytic cases, and lifted arms and hands against the demo's
true 3D motion projected through its camera."""

from __future__ import annotations

import numpy as np
import pytest

from retarget_framework.errors import InputError
from retarget_framework.geometry import project
from retarget_framework.types import BODY_KEYPOINTS, N_BODY
from retarget_plugins.observers.demo import SEQUENCES, DemoObserver
from retarget_plugins.observers.lift2d import (
    MIN_KEYPOINT_CONF,
    hand_size_depth,
    lift_body,
    lift_hands,
    ray_sphere,
    rays,
    segment_candidates,
    viterbi,
)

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


# ------------------------------------------------------------------------ geometry


def test_ray_sphere_known_roots_and_the_touching_case() -> None:
    parent = np.array([0.3, 0.0, 2.0])
    roots, touching = ray_sphere(parent, np.array([0.0, 0.0, 1.0]), np.array(0.5))
    np.testing.assert_allclose(roots, [[0.0, 0.0, 1.6], [0.0, 0.0, 2.4]], atol=1e-12)
    assert not touching
    # A segment shorter than the ray's distance: the nearest point, both roots.
    roots, touching = ray_sphere(parent, np.array([0.0, 0.0, 2.0]), np.array(0.2))
    np.testing.assert_allclose(roots, [[0.0, 0.0, 2.0]] * 2, atol=1e-12)
    assert touching


def test_segment_candidates_with_an_exact_length_are_the_ray_sphere_roots(
    rng: np.random.Generator,
) -> None:
    parent = rng.uniform([-0.3, -0.3, 1.8], [0.3, 0.3, 2.6], (50, 3))
    child = parent + 0.3 * rng.normal(size=(50, 3)) / np.sqrt(3)
    length = np.linalg.norm(child - parent, axis=-1)
    ray = child / child[:, 2:3]
    exact, _ = ray_sphere(parent, ray, length)
    found, cost = segment_candidates(
        parent, ray, length, 0.01 * length, lambda c: np.zeros(c.shape[:-1])
    )
    # A grid of 2.5 % of the length refined by a parabola through its best three points:
    # the candidates' directions are the roots' within 1° (worst where the two roots
    # nearly meet and the cost is not a parabola), typically far closer.
    angle = _angle_deg(found - parent[:, None], exact - parent[:, None])
    assert angle.max() < 1.0 and np.median(angle) < 0.05
    # The cost reported is the best grid point's (within half a step of the root: at most
    # ~1.25 % of the length off, 1.6 units at σ = 1 %), equal on both branches (the
    # length is symmetric about the ray's nearest point and the prior is flat).
    assert cost.max() < 2.0
    np.testing.assert_allclose(cost[:, 0], cost[:, 1], rtol=1e-9, atol=1e-12)


def test_viterbi_trades_priors_against_switching() -> None:
    T = 6
    points = np.zeros((1, T, 2, 1, 3))
    points[0, :, 1, 0, 0] = 1.0  # state 1 sits 1 m from state 0
    cost = np.zeros((1, T, 2))
    cost[0, :3, 1] = 5.0  # state 0 preferred first, state 1 later
    cost[0, 3:, 0] = 5.0
    # Switching once (1 / 0.5² = 4) beats staying (3 × 5 = 15)...
    np.testing.assert_array_equal(viterbi(cost, points, 0.5)[0], [0, 0, 0, 1, 1, 1])
    # ...unless switching costs more than the priors (1 / 0.2² = 25).
    assert len(set(viterbi(cost, points, 0.2)[0])) == 1
    # NaN points add no transition cost.
    points[0, 3] = np.nan
    np.testing.assert_array_equal(viterbi(cost, points, 0.2)[0], [0, 0, 0, 1, 1, 1])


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


def test_rays_have_unit_depth() -> None:
    K = np.array([[500.0, 0, 320], [0, 400.0, 240], [0, 0, 1]])
    r = rays(np.array([[320.0, 240.0], [820.0, 640.0]]), K)
    np.testing.assert_allclose(r, [[0.0, 0.0, 1.0], [1.0, 1.0, 1.0]])
