"""merge_observations: the frame-index merge rules, on hand-made sources with known answers."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.observations import merge_observations
from retarget_framework.types import LEFT, N_BODY, RIGHT, Observations

K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
T = 6


def _body(name: str, rng: np.random.Generator, *, init: bool, **kw) -> Observations:
    args = dict(
        sequence="clip",
        fps=30.0,
        image_size=(640, 480),
        intrinsics=K,
        valid=np.ones(T, dtype=bool),
        sources=(name,),
        body_2d=rng.uniform(0, 400, (T, N_BODY, 2)),
        body_2d_conf=np.ones((T, N_BODY)),
        hand_2d=rng.uniform(0, 400, (T, 2, 21, 2)),
        hand_2d_conf=np.ones((T, 2, 21)),
    )
    if init:
        args.update(
            init_body_3d=rng.normal(size=(T, N_BODY, 3)),
            init_hand_3d=rng.normal(size=(T, 2, 21, 3)),
            init_params={"mhr_model_params": rng.normal(size=(T, 204))},
        )
    args.update(kw)
    return Observations(**args)  # type: ignore[arg-type]


def _hands(rng: np.random.Generator, **kw) -> Observations:
    conf = np.ones((T, 2, 21))
    conf[2, RIGHT] = 0.0  # the hand tracker missed the right hand in frame 2
    args = dict(
        sequence="clip",
        fps=30.0,
        image_size=(640, 480),
        intrinsics=K * np.array([[1.1, 1, 1], [1, 1.1, 1], [1, 1, 1]]),
        valid=np.ones(T, dtype=bool),
        sources=("hands",),
        hand_2d=rng.uniform(0, 400, (T, 2, 21, 2)),
        hand_2d_conf=conf,
        hand_local_3d=rng.normal(size=(T, 2, 21, 3)),
        hand_local_conf=(conf.max(axis=2) > 0).astype(float),
        notes=("a hand note",),
    )
    args.update(kw)
    return Observations(**args)  # type: ignore[arg-type]


def test_paper_merge_takes_each_part_from_its_source(rng: np.random.Generator) -> None:
    framewise = _body("framewise", rng, init=True)
    video_valid = np.ones(T, dtype=bool)
    video_valid[4] = False
    video = _body("video", rng, init=False, valid=video_valid)
    hands = _hands(rng, valid=np.zeros(T, dtype=bool))  # hand-only sources do not vote
    merged = merge_observations([framewise, video, hands])
    assert merged.sources == ("framewise", "video", "hands")
    assert merged.valid.tolist() == [True, True, True, True, False, True]
    assert merged.init_body_3d is framewise.init_body_3d
    assert merged.init_params["mhr_model_params"] is framewise.init_params["mhr_model_params"]
    np.testing.assert_array_equal(merged.intrinsics, K)
    # Body 2D: equal confidences -> the plain mean.
    assert merged.body_2d is not None and framewise.body_2d is not None
    assert video.body_2d is not None
    np.testing.assert_allclose(merged.body_2d, (framewise.body_2d + video.body_2d) / 2)
    # Hands from the hand tracker, except the slot it missed (framewise's, the next in order).
    assert merged.hand_2d is not None and hands.hand_2d is not None
    assert framewise.hand_2d is not None
    np.testing.assert_array_equal(merged.hand_2d[2, RIGHT], framewise.hand_2d[2, RIGHT])
    np.testing.assert_array_equal(merged.hand_2d[2, LEFT], hands.hand_2d[2, LEFT])
    np.testing.assert_array_equal(merged.hand_2d[:2], hands.hand_2d[:2])
    assert merged.hand_local_3d is hands.hand_local_3d or np.array_equal(
        merged.hand_local_3d, hands.hand_local_3d
    )
    assert "hands: a hand note" in merged.notes
    assert any("focal length of hands" in n for n in merged.notes)
    assert any("hand_2d: 1 (frame, hand) slot(s)" in n for n in merged.notes)


def test_body_2d_is_the_confidence_weighted_mean(rng: np.random.Generator) -> None:
    a = _body("a", rng, init=True, body_2d_conf=np.full((T, N_BODY), 0.75))
    conf_b = np.full((T, N_BODY), 0.25)
    conf_b[0] = 0.0  # b does not see frame 0: a's values alone
    b = _body("b", rng, init=False, body_2d_conf=conf_b)
    merged = merge_observations([a, b])
    assert merged.body_2d is not None and a.body_2d is not None and b.body_2d is not None
    np.testing.assert_allclose(merged.body_2d[0], a.body_2d[0])
    np.testing.assert_allclose(merged.body_2d[1:], 0.75 * a.body_2d[1:] + 0.25 * b.body_2d[1:])
    assert merged.body_2d_conf is not None
    np.testing.assert_allclose(merged.body_2d_conf, 0.75)
    assert any("differ by" in n and "different people" in n for n in merged.notes)


def test_frame_count_mismatch_lists_every_source(rng: np.random.Generator) -> None:
    a = _body("a", rng, init=True)
    short = _hands(rng)
    cut = Observations(
        sequence="clip", fps=30.0, image_size=(640, 480), intrinsics=K,
        valid=np.ones(4, dtype=bool), sources=("short",),
        hand_2d=short.hand_2d[:4] if short.hand_2d is not None else None,
        hand_2d_conf=short.hand_2d_conf[:4] if short.hand_2d_conf is not None else None,
    )  # fmt: skip
    with pytest.raises(InputError) as info:
        merge_observations([a, cut])
    assert "a: 6 frames at 30 fps" in str(info.value) and "short: 4 frames at 30 fps" in str(
        info.value
    )
    assert "observer.align=truncate" in str(info.value)
    merged = merge_observations([a, cut], align="truncate")
    assert merged.frames == 4
    assert merged.init_body_3d is not None and a.init_body_3d is not None
    np.testing.assert_array_equal(merged.init_body_3d, a.init_body_3d[:4])
    assert merged.init_params["mhr_model_params"].shape == (4, 204)
    assert any("kept the first 4 frames" in n for n in merged.notes)


def test_fps_and_image_size_must_agree(rng: np.random.Generator) -> None:
    a = _body("a", rng, init=True)
    with pytest.raises(InputError, match=r"frame rate.*a: 6 frames at 30 fps.*b: 6 frames at 25"):
        merge_observations([a, _body("b", rng, init=False, fps=25.0)], align="truncate")
    with pytest.raises(InputError, match="image size"):
        merge_observations([a, _body("b", rng, init=False, image_size=(320, 240))])
    with pytest.raises(ConfigError, match=r"observer\.align='pad'"):
        merge_observations([a, a], align="pad")
    with pytest.raises(InputError, match="at least one source"):
        merge_observations([])


def test_validity_without_body_sources_is_the_union(rng: np.random.Generator) -> None:
    v1 = np.array([1, 1, 0, 0, 0, 0], dtype=bool)
    v2 = np.array([0, 0, 0, 1, 1, 0], dtype=bool)
    merged = merge_observations([_hands(rng, valid=v1), _hands(rng, valid=v2)])
    assert merged.valid.tolist() == (v1 | v2).tolist()


def test_keypoint_noise_is_seeded_per_sequence_and_keeps_unseen_points_unseen() -> None:
    from retarget_framework.observations import NoisyObserver, perturb_keypoints
    from retarget_plugins.observers.demo import DemoObserver

    demo = DemoObserver(sequence="name")
    clean = demo.observe("name")
    assert clean.body_2d is not None and clean.hand_2d is not None
    hand_2d = clean.hand_2d.copy()
    hand_2d[5:8, 0] = np.nan  # a hand the tracker missed
    clean = dataclasses.replace(clean, hand_2d=hand_2d)
    a = perturb_keypoints(clean, 3.0, seed=1)
    b = perturb_keypoints(clean, 3.0, seed=1)
    c = perturb_keypoints(clean, 3.0, seed=2)
    assert a.body_2d is not None and b.body_2d is not None and c.body_2d is not None
    np.testing.assert_array_equal(a.body_2d, b.body_2d)  # deterministic
    assert not np.array_equal(a.body_2d, c.body_2d)  # and seeded
    d = a.body_2d - clean.body_2d
    assert np.std(d) == pytest.approx(3.0, rel=0.05)
    assert a.hand_2d is not None and np.isnan(a.hand_2d[5:8, 0]).all()
    assert perturb_keypoints(clean, 0.0, seed=1) is clean
    wrapped = NoisyObserver(demo, 3.0, seed=1)
    assert wrapped.sequences() == demo.sequences()
    assert "noise_px=3" in repr(wrapped) and any(
        "noise_px=3" in n for n in wrapped.observe("name").notes
    )
    with pytest.raises(ConfigError, match=r"observer\.noise_px"):
        NoisyObserver(demo, -1.0, seed=0)
    with pytest.raises(ConfigError, match=r"observer\.noise_px"):
        NoisyObserver(demo, "loud", seed=0)  # type: ignore[arg-type]


def test_every_observer_takes_noise_px_on_the_command_line() -> None:
    """The framework gives every observer the option (its schema need not declare it)."""
    from hydra import compose, initialize_config_module

    from retarget_framework.api import build_pipeline
    from retarget_framework.observations import NoisyObserver
    from retarget_framework.plugins import register_configs

    register_configs()
    pose = "../shared/data/pose2d/football_wholebody2d.pose"
    with initialize_config_module("retarget_conf", version_base="1.3"):
        cfg = compose(
            "config",
            overrides=[
                "+robot=haier_s01",
                "+solver=batched",
                "observer=pose_file",
                f"observer.path={Path(__file__).parents[1] / pose}",
                "observer.noise_px=2.5",
            ],
        )
    pipe, _ = build_pipeline(cfg)
    assert isinstance(pipe.observer, NoisyObserver) and pipe.observer.noise_px == 2.5
    assert type(pipe.observer.inner).__name__ == "PoseFileObserver"
