"""Selection across time: the Viterbi choice, branch propagation, candidate keeping."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from retarget_framework.continuity import (
    DISTINCT_RAD,
    JUMP_RAD,
    admissible,
    apply_continuity,
    check_continuity,
    keep_candidates,
    select_continuous,
)
from retarget_framework.errors import ConfigError
from retarget_framework.types import IKCandidates, IKResult


def _path_cost(q, r, weight, pick):
    idx = np.arange(len(pick))
    qs = q[idx, pick]
    return float(r[idx, pick].sum() + weight * np.sum(np.diff(qs, axis=0) ** 2))


@pytest.mark.parametrize("seed", range(6))
def test_viterbi_is_the_exact_minimum_over_every_path(seed):
    rng = np.random.default_rng(seed)
    T, K, A = 6, 3, 2
    q = rng.normal(size=(T, K, A))
    r = rng.uniform(0.0, 1.0, size=(T, K))
    r[rng.uniform(size=(T, K)) < 0.2] = np.nan
    r[:, 0] = np.nan_to_num(r[:, 0], nan=0.5)  # every frame keeps one candidate
    weight = 0.7
    pick = select_continuous(q, r, weight)
    best = min(
        _path_cost(q, r, weight, np.array(p))
        for p in itertools.product(range(K), repeat=T)
        if all(np.isfinite(r[t, k]) for t, k in enumerate(p))
    )
    assert np.all(np.isfinite(r[np.arange(T), pick]))
    assert _path_cost(q, r, weight, pick) == pytest.approx(best, abs=1e-12)


def test_equal_branches_listed_in_alternating_order_are_not_alternated():
    """The per-frame choice flips between two equally good branches (rounding decides);
    the selection stays on one."""
    T = 10
    a, b = np.zeros(2), np.array([np.pi, -np.pi])
    q = np.stack([np.stack([a, b]) if t % 2 else np.stack([b, a]) for t in range(T)])
    r = np.full((T, 2), 0.01)
    pick = select_continuous(q, r, weight=0.1)
    chosen = q[np.arange(T), pick]
    assert np.max(np.abs(np.diff(chosen, axis=0))) == 0.0
    assert np.all(select_continuous(q, r, weight=0.0) == 0), "w = 0: each frame's own best"


def test_a_frame_without_candidates_cuts_the_chain():
    q = np.zeros((3, 2, 1))
    q[:, 1] = 1.0
    r = np.array([[0.0, 0.1], [np.nan, np.nan], [0.1, 0.0]])
    pick = select_continuous(q, r, weight=100.0)
    assert pick.tolist() == [0, 0, 1], "no penalty across the cut: each side its own best"


def test_keep_candidates_puts_the_frame_choice_first_and_drops_duplicates():
    q = np.array([[0.0], [0.01], [1.0], [2.0], [3.0]])
    key = np.array([0.1, 0.0, 0.2, np.inf, 0.3])
    kept = keep_candidates(q, key, 3, DISTINCT_RAD, best=0)
    assert kept.tolist() == [0, 2, 4], "entry 1 duplicates the best; 3 is invalid"
    assert keep_candidates(q, key, 1, DISTINCT_RAD, best=2).tolist() == [2]
    assert keep_candidates(q[:1], key[:1], 3, DISTINCT_RAD, best=0).tolist() == [0, -1, -1]


def _result(q_best, cands_q, cands_r):
    T = q_best.shape[0]
    return IKResult(
        q_arms=q_best,
        residual=np.nanmin(cands_r, axis=1),
        converged=np.ones(T, dtype=bool),
        stage_residuals=np.zeros((T, 4)),
        fallback=np.zeros(T, dtype=bool),
        candidates=IKCandidates(
            cands_q,
            cands_r,
            np.isfinite(cands_r),
            np.zeros((*cands_r.shape, 4)),
        ),
    )


def test_a_branch_is_carried_across_a_segment_its_starts_never_found():
    """Frames 4-7 found only branch B, the others only branch A, with equal cost: the
    per-frame choice jumps twice; carrying A across (a refine that stays on the branch it
    starts from) lets the selection keep A throughout."""
    T = 12
    t = np.arange(T, dtype=float)
    branch_a = np.stack([0.02 * t, np.zeros(T)], axis=1)
    branch_b = branch_a + np.array([np.pi, 2.0])
    on_b = (t >= 4) & (t <= 7)
    q_best = np.where(on_b[:, None], branch_b, branch_a)
    cands_q = np.full((T, 2, 2), np.nan)
    cands_q[:, 0] = q_best
    cands_r = np.full((T, 2), np.nan)
    cands_r[:, 0] = 0.01
    result = _result(q_best, cands_q, cands_r)
    calls = []

    def refine(frames, starts):
        calls.append(frames.copy())
        # the nearest configuration of the frame's branch to the start: the same branch
        target = np.where(
            (np.abs(starts[:, 1] - 2.0) < 1.0)[:, None], branch_b[frames], branch_a[frames]
        )
        return target, np.full(len(frames), 0.01), np.ones(len(frames), dtype=bool)

    plain = apply_continuity(result, weight=0.1, tolerance=0.25)
    assert np.max(np.abs(np.diff(plain.q_arms, axis=0))) > JUMP_RAD, "nothing to choose from"
    carried = apply_continuity(result, weight=0.1, tolerance=0.25, refine=refine)
    assert np.max(np.abs(np.diff(carried.q_arms, axis=0))) < 0.03
    assert calls, "the refine callback was used"
    assert np.all(carried.residual == pytest.approx(0.01))


def test_a_carried_branch_that_fits_much_worse_is_not_taken():
    """Continuity chooses among configurations that fit about as well as the frame's
    best; it never trades a worse fit for smoothness."""
    T = 8
    branch_a = np.zeros((T, 1))
    branch_b = np.full((T, 1), 1.0)
    on_b = np.arange(T) >= 4
    q_best = np.where(on_b[:, None], branch_b, branch_a)
    cands_q = q_best[:, None, :].copy()
    cands_r = np.full((T, 1), 0.0)
    result = _result(q_best, cands_q, cands_r)

    def refine(frames, starts):
        return starts.copy(), np.full(len(frames), 10.0), np.ones(len(frames), dtype=bool)

    carried = apply_continuity(result, weight=0.1, tolerance=0.25, refine=refine)
    assert np.array_equal(carried.q_arms, q_best), "the carried branch is not admissible"


@pytest.mark.parametrize(
    ("mode", "weight", "count", "message"),
    [
        ("smooth", 0.1, 4, "solver.continuity must be one of viterbi, none"),
        ("viterbi", -1.0, 4, "solver.continuity_weight must be a number >= 0"),
        ("viterbi", float("nan"), 4, "solver.continuity_weight must be a number >= 0"),
        ("none", 0.1, 0, "solver.continuity_candidates must be >= 1"),
    ],
)
def test_continuity_options_are_validated(mode, weight, count, message):
    with pytest.raises(ConfigError, match=message):
        check_continuity(mode, weight, count, 0.25)


def test_a_candidate_much_worse_than_the_frame_best_is_never_chosen():
    q = np.zeros((3, 2, 1))
    q[:, 1] = 3.0
    q[1, 0], q[1, 1] = 3.0, 0.0  # frame 1: its best is the far one
    r = np.array([[0.0, 0.0], [0.0, 0.5], [0.0, 0.0]])
    ok = np.where(admissible(r, 0.25), r, np.nan)
    pick = select_continuous(q, ok, weight=10.0)
    assert pick[1] == 0, "the continuous candidate (0.5 worse) is not admissible"
    with pytest.raises(ConfigError, match=r"solver\.continuity_tolerance must be a number >= 0"):
        check_continuity("viterbi", 0.1, 4, -0.5)


@pytest.mark.parametrize("solver_name", ["batched", "pinocchio"])
def test_arms_overhead_keep_one_shoulder_branch(haier, solver_name):
    """The demo's hands_above_frame from its exact truth: with the arms overhead two
    shoulder branches reach the targets about equally well, and the per-frame choice
    flips between them (steps of ~180°/frame). The selection across time removes every
    flip at the price of at most 10% more residual."""
    from retarget_plugins.observers.demo import DemoObserver
    from retarget_plugins.solvers.batched import BatchedSolver
    from retarget_plugins.solvers.pinocchio_solver import PinocchioSolver
    from retarget_plugins.targets.geometry import RelativeGeometry

    truth = DemoObserver(sequence="hands_above_frame").observe("hands_above_frame").truth
    targets = RelativeGeometry().extract(truth.motion, haier)
    solver_type = {"batched": BatchedSolver, "pinocchio": PinocchioSolver}[solver_name]
    steps, residual = {}, {}
    for mode in ("none", "viterbi"):
        result = solver_type(workers=1, continuity=mode).solve(targets, haier)
        steps[mode] = np.degrees(np.abs(np.diff(result.q_arms, axis=0))).max(axis=1)
        residual[mode] = float(np.nanmean(result.residual))
    assert np.sum(steps["none"] > 90.0) >= 5, "the per-frame choice flips (the case exists)"
    assert np.sum(steps["viterbi"] > 90.0) == 0
    assert steps["viterbi"].max() < 60.0
    assert residual["viterbi"] <= 1.1 * residual["none"]
