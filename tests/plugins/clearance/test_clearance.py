"""Bilateral clearance: distance gradients, minimal adjustment, the bilateral demo sign."""

from __future__ import annotations

import numpy as np
import pytest

from retarget_framework.errors import ConfigError
from retarget_framework.types import RobotTrajectory
from retarget_plugins.clearance.arm_geometry import CHECK_TOLERANCE_M
from retarget_plugins.clearance.bilateral import (
    MAX_STEP_RAD,
    BilateralClearance,
    NoClearance,
    frame_configurations,
)

FD_STEP_RAD = 1e-6
GRADIENT_TOL = 1e-4  # [m/rad] analytic vs central differences (GJK witness-point accuracy)
PENETRATION_FD_STEP_RAD = 1e-4
PENETRATION_GRADIENT_TOL = 2e-3  # [m/rad]; a turned sign is off by twice the gradient
MARGIN_TOL_M = 1e-6
GJK_TOL_M = 1e-9  # two GJK runs of one pair from different warm starts [m]


def _near_configuration(haier, rng: np.random.Generator) -> np.ndarray:
    """Commands with the arms a few centimetres apart (rejection sampling)."""
    clearance = BilateralClearance()
    while True:
        cmd = haier.reference_commands.copy()
        cmd[: haier.arm_dof] = rng.uniform(haier.arm_lower, haier.arm_upper)
        d, _ = clearance.distances(haier, cmd)
        if 0.005 < d.min() < 0.05:
            return cmd


def _crossed_configuration(haier, rng: np.random.Generator) -> np.ndarray:
    """Commands with the arms through each other by 3-30 mm (rejection sampling)."""
    clearance = BilateralClearance()
    while True:
        cmd = haier.reference_commands.copy()
        cmd[: haier.arm_dof] = rng.uniform(haier.arm_lower, haier.arm_upper)
        if -0.03 < clearance.pair_distances(haier, cmd).min() < -0.003:
            return cmd


def _finite_difference_gradients(
    clearance, haier, cmd: np.ndarray, step_rad: float = FD_STEP_RAD
) -> np.ndarray:
    d = clearance.distances(haier, cmd)[0]
    fd = np.zeros((d.shape[0], haier.arm_dof))
    for j in range(haier.arm_dof):
        step = np.zeros_like(cmd)
        step[j] = step_rad
        fd[:, j] = (
            clearance.distances(haier, cmd + step)[0] - clearance.distances(haier, cmd - step)[0]
        ) / (2 * step_rad)
    return fd


def _trajectory(haier, q: np.ndarray) -> RobotTrajectory:
    T = q.shape[0]
    return RobotTrajectory(
        sequence="test",
        q=q,
        names=haier.command_names,
        fps=30.0,
        t=np.arange(T) / 30.0,
        residual=np.zeros(T),
    )


def test_distance_gradients_match_finite_differences(haier, rng: np.random.Generator) -> None:
    clearance = BilateralClearance()
    cmd = _near_configuration(haier, rng)
    _, grad = clearance.distances(haier, cmd)
    np.testing.assert_allclose(
        grad, _finite_difference_gradients(clearance, haier, cmd), atol=GRADIENT_TOL
    )


def test_gradients_of_crossed_arms_point_out_of_the_overlap(
    haier, rng: np.random.Generator
) -> None:
    """Penetrating (negative) distances have the signed distance's gradient too: coal's
    witness points point into the overlap there, and a gradient built on them pushed
    crossed arms deeper."""
    clearance = BilateralClearance()
    cmd = _crossed_configuration(haier, rng)
    d, grad = clearance.distances(haier, cmd)
    # EPA's penetration depth is accurate to ~1e-7 m, so the steps are larger here.
    fd = _finite_difference_gradients(clearance, haier, cmd, PENETRATION_FD_STEP_RAD)
    crossed = d < 0
    assert crossed.any()
    np.testing.assert_allclose(grad[crossed], fd[crossed], atol=PENETRATION_GRADIENT_TOL)


def test_crossed_arms_are_pulled_apart(haier, rng: np.random.Generator) -> None:
    """A smooth motion into a 3-30 mm interpenetration and back ends the margin apart."""
    crossed = _crossed_configuration(haier, rng)
    q = _approach(haier, crossed, 25)
    clearance = BilateralClearance()
    result = clearance.adjust(_trajectory(haier, q), haier)
    assert result.adjusted.any()
    assert not result.infeasible.any()
    assert result.min_distance_m.min() >= clearance.margin_m - MARGIN_TOL_M


def test_without_a_ramp_only_violating_frames_move_and_they_end_clear(
    haier, rng: np.random.Generator
) -> None:
    near = _near_configuration(haier, rng)
    q = np.stack([haier.reference_commands, near, haier.reference_commands])
    d_near = BilateralClearance().distances(haier, near)[0].min()
    margin = d_near + 0.03  # force an adjustment of the middle frame
    result = BilateralClearance(margin_m=margin, ramp_s=0.0).adjust(_trajectory(haier, q), haier)
    np.testing.assert_array_equal(result.adjusted, [False, True, False])
    np.testing.assert_array_equal(result.trajectory.q[[0, 2]], q[[0, 2]])
    assert not result.infeasible.any()
    assert result.min_distance_m[1] >= margin - MARGIN_TOL_M
    moved = result.trajectory.q[1]
    # Hands untouched, arms inside their limits, and the change is small.
    np.testing.assert_array_equal(moved[haier.arm_dof :], near[haier.arm_dof :])
    assert np.all(moved[: haier.arm_dof] >= haier.arm_lower - 1e-12)
    assert np.all(moved[: haier.arm_dof] <= haier.arm_upper + 1e-12)
    assert np.linalg.norm(moved - near) < 0.5
    assert result.notes and "1 frame(s) adjusted" in result.notes[0]


def test_the_trust_region_grows_where_the_linearisation_holds(haier) -> None:
    """A frame that must move farther than three first-size steps allow (the margin 0.3 m
    beyond where its arms are) is cleared within three SQP steps: each step that the
    trust region cut short and that improved the window lets the next one go farther. A
    fixed region stops 0.065 m short here."""
    near = _near_configuration(haier, np.random.default_rng(0))
    q = np.stack([haier.reference_commands, near, haier.reference_commands])
    margin = BilateralClearance().distances(haier, near)[0].min() + 0.3
    clearance = BilateralClearance(margin_m=margin, ramp_s=0.0, max_iterations=3)
    result = clearance.adjust(_trajectory(haier, q), haier)
    assert not result.infeasible.any()
    assert result.min_distance_m[1] >= margin - MARGIN_TOL_M
    change = np.abs(result.trajectory.q[1, : haier.arm_dof] - near[: haier.arm_dof]).max()
    assert change > 3 * MAX_STEP_RAD


def _approach(haier, near: np.ndarray, frames: int) -> np.ndarray:
    """(frames, C) a smooth approach from the reference to ``near`` and back."""
    bump = np.sin(np.linspace(0.0, np.pi, frames)) ** 2
    return haier.reference_commands + bump[:, None] * (near - haier.reference_commands)


def test_a_correction_fades_in_and_out_over_the_ramp(haier, rng: np.random.Generator) -> None:
    near = _near_configuration(haier, rng)
    q = _approach(haier, near, 25)
    margin = BilateralClearance().distances(haier, near)[0].min() + 0.03
    ramp = BilateralClearance(margin_m=margin, ramp_s=0.15).adjust(_trajectory(haier, q), haier)
    alone = BilateralClearance(margin_m=margin, ramp_s=0.0).adjust(_trajectory(haier, q), haier)
    for result in (ramp, alone):
        assert not result.infeasible.any()
        assert result.min_distance_m.min() >= margin - MARGIN_TOL_M
    violating = np.flatnonzero(alone.adjusted)  # the frames closer than the margin
    reach = int(np.ceil(3.0 * 0.15 * 30.0))
    far = np.ones(q.shape[0], dtype=bool)
    far[max(violating[0] - reach, 0) : violating[-1] + reach + 1] = False
    np.testing.assert_array_equal(ramp.trajectory.q[far], q[far])
    assert ramp.adjusted.sum() > violating.shape[0]  # neighbours share the correction

    def correction_step(result) -> float:
        x = result.trajectory.q[:, : haier.arm_dof] - q[:, : haier.arm_dof]
        return float(np.abs(np.diff(x, axis=0)).max())

    # Frame-by-frame repair jumps into its correction; the ramp spreads it over frames.
    assert correction_step(ramp) < 0.7 * correction_step(alone)


def test_the_correction_is_the_smallest_smooth_one(haier, rng: np.random.Generator) -> None:
    """A first-order check of optimality: scaling the found correction down by 20% must
    leave a frame closer than the margin (it aims 2 mm beyond it, not further: it is not
    larger than it needs to be)."""
    near = _near_configuration(haier, rng)
    q = _approach(haier, near, 31)
    margin = BilateralClearance().distances(haier, near)[0].min() + 0.02
    clearance = BilateralClearance(margin_m=margin)
    result = clearance.adjust(_trajectory(haier, q), haier)
    assert not result.infeasible.any()
    shrunk = q + 0.8 * (result.trajectory.q - q)
    closest = [clearance.distances(haier, cmd)[0].min() for cmd in shrunk]
    assert min(closest) < margin


def test_the_fast_check_agrees_with_every_pairs_distance(haier, rng: np.random.Generator) -> None:
    # One collision query per frame stands in for the distances: a frame it calls clear
    # must be at least the distance apart (else a violation goes unseen), a frame it does
    # not must get its exact closest distance, and the configurations must be those of
    # RobotKinematics.configuration.
    clearance = BilateralClearance()
    geo = clearance.geometry(haier)
    q = np.tile(haier.reference_commands, (24, 1))
    q[:, : haier.arm_dof] = rng.uniform(haier.arm_lower, haier.arm_upper, (24, haier.arm_dof))
    q[:8] = [_near_configuration(haier, rng) for _ in range(8)]
    q[8:12] = [_crossed_configuration(haier, rng) for _ in range(4)]
    configurations = frame_configurations(haier, q)
    exact = np.array([clearance.pair_distances(haier, cmd).min() for cmd in q])
    for t in range(q.shape[0]):
        np.testing.assert_array_equal(configurations[t], haier.configuration(q[t]))
    for distance in (0.0, 0.02, 0.05, 0.3):
        near = exact < distance
        assert near.any() and not near.all(), "both outcomes are exercised"
        closest = np.array([geo.closest(haier, c, distance) for c in configurations])
        # (EPA's penetration depths differ by ~1e-7 m between warm starts)
        np.testing.assert_allclose(closest[near], exact[near], atol=MARGIN_TOL_M)
        clear = exact >= distance + CHECK_TOLERANCE_M
        np.testing.assert_array_equal(closest[clear], distance)
        assert np.all(closest <= exact + MARGIN_TOL_M), "a bound never exceeds the distance"


def test_frames_the_stage_leaves_keep_their_pose_and_report_a_bound(
    haier, rng: np.random.Generator
) -> None:
    q = np.tile(haier.reference_commands, (12, 1))
    q[:, : haier.arm_dof] = rng.uniform(haier.arm_lower, haier.arm_upper, (12, haier.arm_dof))
    q[:6] = [_near_configuration(haier, rng) for _ in range(6)]
    exact = np.array([BilateralClearance().pair_distances(haier, cmd).min() for cmd in q])
    margin = 0.004  # below every near configuration's 5 mm
    result = BilateralClearance(margin_m=margin).adjust(_trajectory(haier, q), haier)
    clear = ~result.adjusted
    assert clear[:6].all()
    np.testing.assert_array_equal(result.trajectory.q[clear], q[clear])
    assert np.all(result.min_distance_m[clear] >= margin)
    assert np.all(result.min_distance_m[clear] <= exact[clear] + GJK_TOL_M)


@pytest.mark.parametrize("below", [0.0, 0.03, 0.2])
def test_the_broad_phase_keeps_every_distance_that_matters_exact(
    haier, rng: np.random.Generator, below: float
) -> None:
    # Pairs that may be closer than ``below`` and the nearest pair are exact; every other
    # value is a lower bound of its pair's distance that is at least ``below`` and at
    # least the nearest distance (so no skipped pair could change an answer).
    clearance = BilateralClearance()  # exact values agree to GJK's tolerance (its warm
    # start depends on the order of the queries)
    for i in range(30):
        cmd = haier.reference_commands.copy()
        if i % 2:
            cmd = _near_configuration(haier, rng)
        else:
            cmd[: haier.arm_dof] = rng.uniform(haier.arm_lower, haier.arm_upper)
        exact = clearance.pair_distances(haier, cmd)
        pruned = clearance.pair_distances(haier, cmd, below=below)
        assert pruned.min() == pytest.approx(exact.min(), abs=GJK_TOL_M)
        needed = exact < below
        np.testing.assert_allclose(pruned[needed], exact[needed], atol=GJK_TOL_M)
        assert np.all(pruned <= exact + GJK_TOL_M), "a bound never exceeds the distance"
        skipped = np.abs(pruned - exact) > GJK_TOL_M
        assert np.all(pruned[skipped] >= below) and np.all(pruned[skipped] >= exact.min())


def test_an_unreachable_margin_is_reported_infeasible(haier) -> None:
    q = haier.reference_commands[None].copy()
    result = BilateralClearance(margin_m=5.0, max_iterations=3).adjust(_trajectory(haier, q), haier)
    assert result.adjusted[0] and result.infeasible[0]
    assert "still closer" in result.notes[0]


def test_none_changes_nothing_and_measures_nothing(haier) -> None:
    traj = _trajectory(haier, haier.reference_commands[None].copy())
    result = NoClearance().adjust(traj, haier)
    assert result.trajectory is traj and not result.adjusted.any()
    assert np.isnan(result.min_distance_m).all()


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"margin_m": -0.1}, "margin_m"),
        ({"max_iterations": 0}, "max_iterations"),
        ({"ramp_s": -1.0}, "ramp_s"),
        ({"ramp_s": float("nan")}, "ramp_s"),
    ],
)
def test_bad_options_raise_config_errors(options: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        BilateralClearance(**options)


@pytest.mark.slow
def test_bilateral_demo_sign_keeps_the_margin_after_filtering(tmp_path) -> None:
    """The full run of the bilateral sign ``name`` (hands tap 4 cm apart): with a 60 mm
    margin frames must be adjusted, and every output frame keeps the margin or is
    reported infeasible; MuJoCo's independent measurement agrees."""
    from hydra import compose, initialize_config_module

    from retarget_framework.cli import run_config
    from retarget_framework.plugins import register_configs

    register_configs()
    margin = 0.06
    with initialize_config_module(config_module="retarget_conf", version_base="1.3"):
        cfg = compose(
            config_name="config",
            overrides=[
                "+robot=haier_s01",
                "+solver=pinocchio",
                "observer.sequence=name",
                f"clearance.margin_m={margin}",
                f"output.dir={tmp_path}",
                "progress=false",
                "~sinks",
            ],
        )
    m = run_config(cfg)["sequences"]["name"]
    assert m["hands.clearance_adjusted_frames"] > 0
    assert m["hands.clearance_infeasible_frames"] == 0
    assert m["validation.min_clearance_m"] >= margin - 1e-3


def test_a_window_the_nearest_pairs_do_not_clear_is_solved_with_every_pair(
    haier, rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The linearisation takes a frame's nearest pairs only; where that leaves the window
    too close (here, forced: no pair at all) the window is solved again with all of them."""
    import retarget_plugins.clearance.bilateral as module

    near = _near_configuration(haier, rng)
    q = _approach(haier, near, 25)
    margin = BilateralClearance().distances(haier, near)[0].min() + 0.03
    reference = BilateralClearance(margin_m=margin).adjust(_trajectory(haier, q), haier)
    monkeypatch.setattr(module, "MAX_PAIRS_PER_FRAME", 0)
    result = BilateralClearance(margin_m=margin).adjust(_trajectory(haier, q), haier)
    assert not result.infeasible.any()
    assert result.min_distance_m.min() >= margin - MARGIN_TOL_M
    np.testing.assert_allclose(result.trajectory.q, reference.trajectory.q, atol=1e-9)
