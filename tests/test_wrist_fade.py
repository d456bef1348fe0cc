"""Wrist joints faded toward a hand's first and last seen frames."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from retarget_framework.errors import ConfigError
from retarget_framework.geometry import arm_geometry
from retarget_framework.wrist_fade import check_fade_frames, fade_wrists, wrist_joints


def test_wrist_joints_turn_the_palm_and_move_no_arm_point(haier, rng) -> None:
    joints = wrist_joints(haier)
    assert [j.tolist() for j in joints] == [[4, 5, 6], [11, 12, 13]]  # the S01's wrists
    # The property that defines them, at a random configuration (not only the reference):
    q = rng.uniform(haier.arm_lower, haier.arm_upper)
    f0 = haier.features_batch(q[None])
    for side, cols in enumerate(joints):
        moved = q.copy()
        moved[cols] += 0.3
        f = haier.features_batch(moved[None])
        np.testing.assert_allclose(f.wrist[:, side], f0.wrist[:, side], atol=1e-12)
        np.testing.assert_allclose(f.elbow[:, side], f0.elbow[:, side], atol=1e-12)
        assert np.abs(f.palm_rotation[:, side] - f0.palm_rotation[:, side]).max() > 0.1
        # The last joint before the wrists (the elbow) moves the wrist point.
        bent = q.copy()
        bent[cols[0] - 1] += 0.3
        assert (
            np.abs(haier.features_batch(bent[None]).wrist[:, side] - f0.wrist[:, side]).max() > 1e-3
        )


def test_fade_is_a_raised_cosine_toward_the_nearest_seen_frame() -> None:
    # One side, joints 0 (wrist) and 1 (not): free value 0, seen frames 6-9 and 20-21 at 1.
    T, F = 30, 3
    seen = np.zeros((T, 1), dtype=bool)
    seen[[6, 7, 8, 9, 20, 21], 0] = True
    q = np.where(seen, 1.0, 0.0) * np.ones((T, 2))
    q[:, 1] = -2.0
    out = fade_wrists(q, seen, [np.array([0])], F)
    k = np.array([min(abs(t - s) for s in np.flatnonzero(seen)) for t in range(T)])
    expected = np.where(k <= F, 0.5 * (1 + np.cos(np.pi * k / (F + 1))), 0.0)
    np.testing.assert_allclose(out[:, 0], expected, atol=1e-12)
    np.testing.assert_array_equal(out[:, 1], -2.0)  # not a wrist joint
    np.testing.assert_array_equal(out[seen[:, 0]], q[seen[:, 0]])  # seen frames untouched
    # A short gap between two different seen values: both pull, the weights sum to ≤ 1,
    # the path stays between them, and it is continuous (no step beyond the ramp's).
    seen2 = np.zeros((12, 1), dtype=bool)
    seen2[[0, 1, 10, 11], 0] = True
    q2 = np.zeros((12, 1))
    q2[:2], q2[10:] = -1.0, 1.0
    out2 = fade_wrists(q2, seen2, [np.array([0])], 6)[:, 0]
    assert np.all(out2 >= -1.0) and np.all(out2 <= 1.0)
    assert np.all(np.diff(out2[1:11]) >= -1e-12), "monotone from one seen value to the other"
    # Off, never seen, always seen: nothing changes.
    for mask, frames in ((seen, 0), (np.zeros((T, 1), bool), F), (np.ones((T, 1), bool), F)):
        np.testing.assert_array_equal(fade_wrists(q, mask, [np.array([0])], frames), q)


@pytest.mark.parametrize("bad", [-1, 1.5, True, "3"])
def test_fade_frames_option_is_validated(bad) -> None:
    with pytest.raises(ConfigError, match=r"solver\.wrist_fade_frames must be an integer >= 0"):
        check_fade_frames(bad)


def test_a_hand_coming_into_view_no_longer_snaps_the_wrist(haier, rng) -> None:
    """Both hands unseen for frames 0-9 of a slow motion: without the fade the wrists
    leave their free pose for the palm target in one frame; with it they turn over the
    frames before, and every seen frame and every arm point is as without it."""
    from retarget_framework.robot_check import round_trip_targets
    from retarget_plugins.solvers.batched import BatchedSolver

    T = 20
    _, base = round_trip_targets(haier, 1, 5)
    q_a = rng.uniform(0.7 * haier.arm_lower, 0.7 * haier.arm_upper)
    q_true = q_a + np.linspace(0.0, 0.2, T)[:, None]
    f = haier.features_batch(q_true)
    geo = arm_geometry(f.shoulder, f.elbow, f.wrist)
    palm_weight = np.ones((T, 2))
    palm_weight[:10] = 0.0
    targets = dataclasses.replace(
        base,
        active=np.ones((T, 2), dtype=bool),
        palm_rotation_robot=f.palm_rotation,
        upper_arm_dir_robot=geo.upper_arm,
        forearm_dir_robot=geo.forearm,
        elbow_flexion_rad=geo.flexion_rad,
        elbow_bend_dir_robot=geo.bend_dir,
        elbow_bend_weight=geo.bend_weight,
        wrist_relation=None,
        bilateral_weight=None,
        palm_weight=palm_weight,
    )
    snap = BatchedSolver(workers=1, wrist_fade_frames=0).solve(targets, haier).q_arms
    fade = BatchedSolver(workers=1).solve(targets, haier).q_arms
    wrists = np.concatenate(wrist_joints(haier))
    step = lambda q: np.degrees(np.abs(np.diff(q[:, wrists], axis=0))).max()  # noqa: E731
    assert step(snap) > 20.0, "the case exists: the wrists snap at frame 10"
    assert step(fade) < 0.5 * step(snap)
    np.testing.assert_array_equal(fade[10:], snap[10:])
    f_snap, f_fade = haier.features_batch(snap), haier.features_batch(fade)
    np.testing.assert_allclose(f_fade.wrist, f_snap.wrist, atol=1e-9)
    np.testing.assert_allclose(f_fade.elbow, f_snap.elbow, atol=1e-9)
    assert np.all(fade >= haier.arm_lower - 1e-12) and np.all(fade <= haier.arm_upper + 1e-12)
