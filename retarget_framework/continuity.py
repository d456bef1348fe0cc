"""Continuity across frames without giving up frame independence.

Every frame is still solved on its own, from the robot's reference and the start
library (the paper's robustness against drift), and keeps its few best valid final
configurations (:class:`~retarget_framework.types.IKCandidates`). Where equally good
configurations exist (the symmetric shoulder branches of an arm held overhead, the free
twist of a nearly straight arm), the per-frame choice picks between them by rounding
and the trajectory jumps by up to 180° in one frame; a filter then averages across the
jump. A dynamic programme over frames (Viterbi over candidates) picks one candidate per
frame minimising

    Σ_t residual_t(k_t) + w · Σ_t ‖q_t(k_t) − q_{t−1}(k_{t−1})‖²

exactly, in O(T·K²) time: the sum of the frames' own costs plus a weighted squared
joint-space step [rad²]. With ``w`` small next to the cost of a visible error a
continuous branch is taken only where it fits about as well as the per-frame best: a
natural 1.5°/frame motion of seven joints costs w · 5e-3, a 180° flip of two joints
w · 20. A sequence whose per-frame choice never steps by more than :data:`JUMP_RAD` is
left as it is (there is no branch change to remove).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from retarget_framework.errors import ConfigError
from retarget_framework.types import BoolArray, FloatArray, IKCandidates, IKResult

JUMP_RAD = np.deg2rad(20.0)  # a step this large (any joint, one frame) is a branch change
PASSES = 3  # propagate-and-select rounds
DISTINCT_RAD = 0.05  # candidates closer than this (max joint gap) are one configuration
ABS_TOLERANCE = 1e-4  # residual any candidate may exceed its frame's best by [cost]
# (1e-4 ≈ a 0.6° direction residual)

# refine(frames (N,), starts (N, A)) -> (q (N, A), residual (N,), converged (N,)): the
# solver's full stage on each frame from a given start.
Refine = Callable[[np.ndarray, FloatArray], tuple[FloatArray, FloatArray, np.ndarray]]

CONTINUITY_MODES = ("viterbi", "none")


def admissible(residual: FloatArray, tolerance: float) -> BoolArray:
    """(T, K) candidates that fit about as well as their frame's best: residual within
    ``tolerance`` (relative) of it, plus :data:`ABS_TOLERANCE`. Only these are selected
    among: continuity may choose between equally good configurations, never trade a
    visibly worse fit for smoothness (a sequence whose targets really jump keeps its
    per-frame fit)."""
    r = np.asarray(residual, dtype=np.float64)
    exists = np.isfinite(r)
    best = np.min(np.where(exists, r, np.inf), axis=1, keepdims=True)
    return exists & (r <= best * (1.0 + tolerance) + ABS_TOLERANCE)


def check_continuity(mode: str, weight: float, candidates: int, tolerance: float) -> None:
    """Raise :class:`ConfigError` naming the option unless the settings are valid."""
    if mode not in CONTINUITY_MODES:
        raise ConfigError(
            f"solver.continuity must be one of {', '.join(CONTINUITY_MODES)}, got {mode!r}"
        )
    if not (np.isfinite(weight) and weight >= 0.0):
        raise ConfigError(f"solver.continuity_weight must be a number >= 0, got {weight}")
    if candidates < 1:
        raise ConfigError(f"solver.continuity_candidates must be >= 1, got {candidates}")
    if not (np.isfinite(tolerance) and tolerance >= 0.0):
        raise ConfigError(f"solver.continuity_tolerance must be a number >= 0, got {tolerance}")


def select_continuous(
    q_arms: FloatArray, residual: FloatArray, weight: float, breaks: BoolArray | None = None
) -> np.ndarray:
    """(T,) the candidate index per frame minimising the module's objective.

    ``q_arms`` (T, K, A) [rad] and ``residual`` (T, K) [cost] hold each frame's
    candidates; a NaN residual marks a missing one. A frame with no candidate, or flagged
    in ``breaks`` (T,), cuts the chain: the frames on either side are selected as
    separate sequences (and such a frame gets index 0). Ties keep the lower index, so
    with ``weight = 0`` the result is every frame's own best (index 0).
    """
    q = np.asarray(q_arms, dtype=np.float64)
    r = np.asarray(residual, dtype=np.float64)
    T, K = r.shape
    pick = np.zeros(T, dtype=np.int64)
    exists = np.isfinite(r)
    cut: np.ndarray = ~np.any(exists, axis=1)
    if breaks is not None:
        cut |= np.asarray(breaks, dtype=bool)
    cost = np.where(exists, r, np.inf)
    total = np.empty((T, K))
    back = np.zeros((T, K), dtype=np.int64)
    start = 0
    while start < T:
        if cut[start]:
            start += 1
            continue
        stop = start
        while stop < T and not cut[stop]:
            stop += 1
        total[start] = cost[start]
        for t in range(start + 1, stop):
            step = np.sum((q[t, :, None, :] - q[t - 1, None, :, :]) ** 2, axis=-1)  # (K, K)
            step = np.where(exists[t][:, None] & exists[t - 1][None, :], step, 0.0)
            through = total[t - 1][None, :] + weight * step  # (K now, K before)
            back[t] = np.argmin(through, axis=1)
            total[t] = cost[t] + through[np.arange(K), back[t]]
        pick[stop - 1] = int(np.argmin(total[stop - 1]))
        for t in range(stop - 1, start, -1):
            pick[t - 1] = back[t, pick[t]]
        start = stop
    return pick


def apply_continuity(
    result: IKResult, weight: float, tolerance: float, refine: Refine | None = None
) -> IKResult:
    """``result`` with each frame's configuration chosen by :func:`select_continuous`
    over its candidates (unchanged when the solver kept none). Fallback frames (holding
    the reference) cut the chain.

    With ``refine``, the candidates first grow where the selection still jumps: a frame's
    library starts need not find the branch its neighbour is on (an arm overhead has two
    shoulder branches, each found from its own starts), so each branch is carried across
    the jump frame by frame (:func:`propagate_branches`) for the selection to choose.
    Only :func:`admissible` candidates are chosen among.
    """
    cands = result.candidates
    if cands is None or not _jumps(result.q_arms, result.fallback).any():
        # Already continuous (no branch change anywhere): the per-frame choice stands, and
        # a long sequence pays nothing for the selection.
        return result
    if refine is not None:
        for _ in range(PASSES):
            grown = propagate_branches(cands, result.fallback, weight, tolerance, refine)
            if grown is None:
                break
            cands = grown
    pick = select_continuous(
        cands.q_arms, _only_admissible(cands.residual, tolerance), weight, result.fallback
    )
    idx = np.arange(len(pick))
    keep = ~np.isfinite(cands.residual[idx, pick])
    if result.fallback is not None:
        keep |= result.fallback
    return IKResult(
        q_arms=np.where(keep[:, None], result.q_arms, cands.q_arms[idx, pick]),
        residual=np.where(keep, result.residual, cands.residual[idx, pick]),
        converged=np.where(keep, result.converged, cands.converged[idx, pick]),
        stage_residuals=(
            None
            if result.stage_residuals is None
            else np.where(keep[:, None], result.stage_residuals, cands.stage_residuals[idx, pick])
        ),
        fallback=result.fallback,
        candidates=cands,
    )


def keep_candidates(
    q_arms: FloatArray, key: FloatArray, count: int, distinct_rad: float, best: int
) -> np.ndarray:
    """(count,) indices of up to ``count`` distinct candidates of one frame (-1 pads):
    ``best`` (the frame's own choice) first, then the others by ``key``; a candidate
    within ``distinct_rad`` (max joint gap) of a kept one is the same configuration.
    ``q_arms`` (N, A), ``key`` (N,) with inf = invalid."""
    order = np.argsort(key, kind="stable")
    kept: list[int] = [best]
    for i in order:
        if len(kept) >= count or not np.isfinite(key[i]):
            break
        if all(np.max(np.abs(q_arms[i] - q_arms[j])) >= distinct_rad for j in kept):
            kept.append(int(i))
    return np.array(kept + [-1] * (count - len(kept)), dtype=np.int64)


def _jumps(q_arms: FloatArray, held: BoolArray | None) -> BoolArray:
    """(T - 1,) steps t → t+1 of a (T, A) trajectory larger than :data:`JUMP_RAD` in any
    joint, between frames not ``held`` (fallback frames hold the reference)."""
    if q_arms.shape[0] < 2:
        return np.zeros(0, dtype=bool)
    step = np.max(np.abs(np.diff(q_arms, axis=0)), axis=1)
    big = step > JUMP_RAD
    if held is not None:
        big &= ~held[:-1] & ~held[1:]
    return big


def _only_admissible(residual: FloatArray, tolerance: float) -> FloatArray:
    return np.where(admissible(residual, tolerance), residual, np.nan)


def propagate_branches(
    cands: IKCandidates,
    fallback: BoolArray | None,
    weight: float,
    tolerance: float,
    refine: Refine,
) -> IKCandidates | None:
    """``cands`` grown by carrying each side's configuration across every jump of the
    current selection (None when the selection has no jump or nothing was added).

    From a jump between frames t and t+1, frame t+1 is refined from frame t's selected
    configuration, t+2 from that result, and so on (and backwards from t+1), until the
    carried configuration rejoins the selection, leaves the sequence, or stops being
    :func:`admissible` there. Deterministic: every carried chain depends only on the
    candidates it starts from.
    """
    T, K, A = cands.q_arms.shape
    pick = select_continuous(
        cands.q_arms, _only_admissible(cands.residual, tolerance), weight, fallback
    )
    idx = np.arange(T)
    q_sel = cands.q_arms[idx, pick]
    held = np.zeros(T, dtype=bool) if fallback is None else np.asarray(fallback, dtype=bool)
    held |= ~np.isfinite(cands.residual[idx, pick])
    jumps = np.flatnonzero(_jumps(q_sel, held))
    if jumps.size == 0:
        return None
    best = np.min(np.where(np.isfinite(cands.residual), cands.residual, np.inf), axis=1)
    limit = best * (1.0 + tolerance) + ABS_TOLERANCE  # (T,) admissible residual
    # A chain: (frame to refine, direction, start q).
    chains: list[tuple[int, int, FloatArray]] = []
    for j in jumps:
        chains.append((int(j + 1), 1, q_sel[j]))
        chains.append((int(j), -1, q_sel[j + 1]))
    added: list[list[tuple[FloatArray, float, bool]]] = [[] for _ in range(T)]
    calls = 0
    while chains and calls < 4 * T:
        frames = np.array([c[0] for c in chains])
        q_new, r_new, conv_new = refine(frames, np.array([c[2] for c in chains]))
        calls += len(chains)
        carried = []
        for (t, d, _), q, r, conv in zip(chains, q_new, r_new, conv_new, strict=True):
            if not (np.isfinite(r) and r <= limit[t]):
                continue
            if np.max(np.abs(q - q_sel[t])) < DISTINCT_RAD:
                continue  # rejoined the selection
            known = [c for c in cands.q_arms[t] if np.all(np.isfinite(c))]
            known += [a[0] for a in added[t]]
            if all(np.max(np.abs(q - c)) >= DISTINCT_RAD for c in known):
                added[t].append((q, float(r), bool(conv)))
            n = t + d
            if 0 <= n < T and not held[n]:
                carried.append((n, d, q))
        chains = carried
    extra = max(len(a) for a in added)
    if extra == 0:
        return None
    q_arms = np.concatenate([cands.q_arms, np.full((T, extra, A), np.nan)], axis=1)
    residual = np.concatenate([cands.residual, np.full((T, extra), np.nan)], axis=1)
    converged = np.concatenate([cands.converged, np.zeros((T, extra), dtype=bool)], axis=1)
    stage = np.concatenate(
        [cands.stage_residuals, np.full((T, extra, cands.stage_residuals.shape[2]), np.nan)],
        axis=1,
    )
    for t, rows in enumerate(added):
        for i, (q, r, conv) in enumerate(rows):
            q_arms[t, K + i], residual[t, K + i], converged[t, K + i] = q, r, conv
            stage[t, K + i, -1] = r
    return IKCandidates(q_arms, residual, converged, stage)
