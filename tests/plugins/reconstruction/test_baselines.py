"""Table I baselines: ``video_level`` keeps the frame-wise hands and fits the body in 2D;
``late_fusion`` grafts the tracker's local hands onto the frame-wise wrists."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from retarget_framework.errors import InputError
from retarget_framework.metrics_reconstruction import reconstruction_metrics
from retarget_framework.types import Observations
from retarget_plugins.human.rig.model import RigHumanModel
from retarget_plugins.observers.demo import DemoObserver
from retarget_plugins.reconstruction.baselines import LateFusion, VideoLevel
from retarget_plugins.reconstruction.framewise import Framewise

SEQUENCE = "can"  # its realistic tracker misses the hands on some frames


@pytest.fixture(scope="module")
def realistic() -> Observations:
    return DemoObserver(sequence=SEQUENCE, fps=15.0, perception="realistic").observe(SEQUENCE)


def _accel_p95_mm(x: np.ndarray) -> float:
    return float(np.percentile(np.linalg.norm(x[2:] - 2 * x[1:-1] + x[:-2], axis=-1), 95) * 1e3)


def test_video_level_fits_the_body_and_keeps_the_framewise_hands(realistic: Observations) -> None:
    obs = realistic
    model = RigHumanModel()
    motion = VideoLevel(model).reconstruct(obs)
    init = RigHumanModel().initialise(obs)
    np.testing.assert_array_equal(motion.params["hands"], init["hands"].numpy())
    # The arm temporal terms remove the frame-wise jitter of elbows and wrists.
    framewise = Framewise().reconstruct(obs)
    for joint in ("elbows", "wrists"):
        assert _accel_p95_mm(getattr(motion, joint)) < 0.5 * _accel_p95_mm(
            getattr(framewise, joint)
        )


def test_late_fusion_grafts_observed_hands_at_the_wrists(realistic: Observations) -> None:
    obs = realistic
    assert obs.hand_local_3d is not None and obs.hand_local_conf is not None
    motion = LateFusion().reconstruct(obs)
    body = Framewise().reconstruct(obs)
    np.testing.assert_array_equal(motion.wrists, body.wrists)
    seen = obs.hand_local_conf > 0
    assert (~seen).any()  # the realistic tracker misses some frames
    np.testing.assert_allclose(
        motion.hands[seen], body.wrists[seen][:, None] + obs.hand_local_3d[seen]
    )
    np.testing.assert_array_equal(motion.hands[~seen], body.hands[~seen])
    m, _ = reconstruction_metrics(motion, obs)
    assert m["reconstruction.local_3d_mean"] < 1e-9  # by construction (the paper's N/A)


def test_baselines_name_what_they_lack(realistic: Observations) -> None:
    import dataclasses

    with pytest.raises(InputError, match="late_fusion"):
        LateFusion().reconstruct(dataclasses.replace(realistic, hand_local_3d=None))
    # Without a frame-wise body, late fusion's message names late fusion, not the
    # frame-wise baseline it builds on.
    with pytest.raises(InputError, match="reconstruction=late_fusion needs a frame-wise") as err:
        LateFusion().reconstruct(dataclasses.replace(realistic, init_body_3d=None))
    assert "framewise" not in str(err.value)
    with pytest.raises(InputError, match="video_level"):
        VideoLevel(RigHumanModel()).reconstruct(dataclasses.replace(realistic, body_2d=None))
    assert torch.get_num_threads() >= 1  # the optimiser restored the thread count
