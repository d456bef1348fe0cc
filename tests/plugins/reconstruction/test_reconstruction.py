"""The frame-wise reconstruction's hips: what the torso frame's spine is built from."""

from __future__ import annotations

import dataclasses

import numpy as np

from retarget_framework.types import BODY_KEYPOINTS
from retarget_plugins.observers.demo import DemoObserver
from retarget_plugins.reconstruction.framewise import MIN_HIP_CONFIDENCE, Framewise, observed_hips

HIPS = [BODY_KEYPOINTS.index("left_hip"), BODY_KEYPOINTS.index("right_hip")]


def test_hips_follow_the_frame_wise_estimate_and_its_shift() -> None:
    obs = DemoObserver().observe("person")
    hips = observed_hips(obs)
    assert hips is not None
    np.testing.assert_array_equal(hips, obs.init_body_3d[:, HIPS])
    shift = np.tile([0.01, -0.02, 0.03], (obs.frames, 1))
    np.testing.assert_allclose(observed_hips(obs, shift), hips + shift[:, None])
    motion = Framewise().reconstruct(obs)
    np.testing.assert_array_equal(motion.hips, hips)


def test_unconfident_hips_and_invalid_frames_are_unseen() -> None:
    obs = DemoObserver().observe("person")
    conf = obs.body_2d_conf.copy()
    conf[5:9, HIPS[0]] = 0.5 * MIN_HIP_CONFIDENCE  # a hip below the frame's bottom edge
    valid = obs.valid.copy()
    valid[20] = False
    hips = observed_hips(dataclasses.replace(obs, body_2d_conf=conf, valid=valid))
    assert hips is not None
    assert np.isnan(hips[5:9, 0]).all() and np.isfinite(hips[5:9, 1]).all()
    assert np.isnan(hips[20]).all() and np.isfinite(hips[21]).all()


def test_no_frame_wise_hips_gives_none() -> None:
    obs = DemoObserver().observe("person")
    body = obs.init_body_3d.copy()
    body[:, HIPS] = np.nan
    assert observed_hips(dataclasses.replace(obs, init_body_3d=body)) is None
    assert observed_hips(dataclasses.replace(obs, init_body_3d=None)) is None
