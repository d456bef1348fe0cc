"""Rotated recordings: the quarter turns are found from the body's keypoints and undone
exactly (pixels about the image centre, camera-aligned vectors about the depth axis)."""

from __future__ import annotations

import numpy as np
import pytest

from retarget_framework.types import BODY_KEYPOINTS
from retarget_plugins.observers.upright import (
    turn_camera_xy,
    turn_matrix,
    turn_px,
    turned_size,
    upright_quarter_turns,
)

K = {name: i for i, name in enumerate(BODY_KEYPOINTS)}
W, H = 640, 480


def _upright_body(frames: int, rng: np.random.Generator) -> np.ndarray:
    """(T, K, 2) an upright person facing the camera [px], a few px of noise."""
    body = np.full((frames, len(BODY_KEYPOINTS), 2), np.nan)
    layout = {
        "nose": (320, 120),
        "neck": (320, 170),
        "left_shoulder": (380, 180),
        "right_shoulder": (260, 180),
        "left_hip": (360, 380),
        "right_hip": (280, 380),
    }
    for name, xy in layout.items():
        body[:, K[name]] = np.asarray(xy) + rng.normal(0.0, 3.0, (frames, 2))
    return body


@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_a_recording_turned_clockwise_is_found_and_turned_back(
    k: int, rng: np.random.Generator
) -> None:
    body = _upright_body(40, rng)
    seen = np.isfinite(body).all(axis=-1)
    # The recording: the upright image turned clockwise by k quarter turns, i.e. the
    # counter-clockwise turn by 4 - k.
    recorded = turn_px(body, (4 - k) % 4, W, H)
    Wr, Hr = turned_size((4 - k) % 4, W, H)
    assert upright_quarter_turns(recorded, seen) == k
    back = turn_px(recorded, k, Wr, Hr)
    np.testing.assert_allclose(back, body, atol=1e-9)
    assert turned_size(k, Wr, Hr) == (W, H)


def test_a_lean_or_too_little_evidence_is_not_a_rotation(rng: np.random.Generator) -> None:
    body = _upright_body(40, rng)
    seen = np.isfinite(body).all(axis=-1)
    # A 30° lean of the whole body is a person leaning, not a rotated recording.
    c, s = np.cos(np.deg2rad(30)), np.sin(np.deg2rad(30))
    centre = np.array([W, H]) / 2.0
    leaning = (body - centre) @ np.array([[c, -s], [s, c]]).T + centre
    assert upright_quarter_turns(leaning, seen) == 0
    assert upright_quarter_turns(body, np.zeros_like(seen)) == 0  # nothing seen


def test_camera_vectors_turn_with_the_pixels() -> None:
    """A point's pixel turns as its camera-frame position does (a camera roll)."""
    f, k = 500.0, 1
    p = np.array([0.3, -0.2, 2.0])  # camera frame [m]
    px = f * p[:2] / p[2] + np.array([W, H]) / 2.0
    q = turn_camera_xy(p, k)
    Wk, Hk = turned_size(k, W, H)
    np.testing.assert_allclose(
        turn_px(px, k, W, H), f * q[:2] / q[2] + np.array([Wk, Hk]) / 2.0, atol=1e-9
    )
    assert np.isclose(q[2], p[2]) and np.allclose(turn_matrix(4), np.eye(2))
