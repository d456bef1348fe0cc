"""Viterbi decoding of discrete states with a switching penalty and a minimum dwell.

The decoder maximises, over state paths s_0..s_{T-1},

    sum_t L[t, s_t]  -  switch_penalty * #{t : s_t != s_{t-1}}

subject to every run of equal states lasting at least ``min_dwell`` frames (the first
and last runs included), so a handshape can neither flicker nor appear for a frame or
two at a transition. The dwell constraint is exact: the state space is expanded to
(state, frames-in-state capped at ``min_dwell``), a left-to-right chain per state whose
last node may leave to any other state's first node.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from retarget_framework.errors import ConfigError
from retarget_framework.jit import jit
from retarget_framework.types import FloatArray, IntArray


class Decoded(NamedTuple):
    path: IntArray  # (T,) state index per frame
    score: float  # objective value of the path [log-likelihood units]


def check_decoder_options(switch_penalty: float, min_dwell: int, *, owner: str) -> None:
    if not (np.isfinite(switch_penalty) and switch_penalty >= 0):
        raise ConfigError(f"{owner}.switch_penalty must be a number >= 0, got {switch_penalty}")
    if isinstance(min_dwell, bool) or int(min_dwell) != min_dwell or min_dwell < 1:
        raise ConfigError(f"{owner}.min_dwell_frames must be an integer >= 1, got {min_dwell}")


def viterbi(log_likelihood: FloatArray, switch_penalty: float, min_dwell: int) -> Decoded:
    """The best path through (T, S) per-frame state scores (see the module docstring).

    Entries of -inf forbid a state in a frame. With fewer than ``min_dwell`` frames the
    whole sequence is one run (of its best state).
    """
    L = np.asarray(log_likelihood, dtype=np.float64)
    if L.ndim != 2 or L.shape[1] == 0:
        raise ValueError(f"log_likelihood must have shape (T, S) with S >= 1, got {L.shape}")
    paths, scores = viterbi_batch(L[None], switch_penalty, min_dwell)
    return Decoded(paths[0], float(scores[0]))


def viterbi_batch(
    log_likelihood: FloatArray, switch_penalty: float, min_dwell: int
) -> tuple[IntArray, FloatArray]:
    """:func:`viterbi` of B independent (T, S) score tables (B, T, S) at once: paths (B, T)
    and scores (B,). One pass over time serves every table (both hands of a sequence), so
    the per-step cost is shared."""
    L = np.asarray(log_likelihood, dtype=np.float64)
    if L.ndim != 3 or L.shape[2] == 0:
        raise ValueError(f"log_likelihood must have shape (B, T, S) with S >= 1, got {L.shape}")
    B, T, _ = L.shape
    if T == 0:
        return np.zeros((B, 0), dtype=np.int64), np.zeros(B)
    D = int(min(min_dwell, T))
    path = np.empty((B, T), dtype=np.int64)
    score = np.empty(B)
    _decode(np.ascontiguousarray(L), float(switch_penalty), D, path, score)
    if not np.all(np.isfinite(score)):
        raise ValueError("no state path satisfies the dwell constraint with finite score")
    return path, score


@jit
def _decode(L: Any, penalty: float, D: int, path: Any, score: Any) -> None:
    """The dynamic programme over (state, frames in state) nodes, then the backtrack.

    ``delta[b, s, d]``: best score of a path ending in state s having spent d + 1 frames
    in it (d = D − 1 means "at least D"). A run may end only from its "at least D" node,
    entering another state's first node at the cost ``penalty``; the best such
    predecessor of state s is the best other state (the highest index among equals, the
    order a stable sort gives). Compiled: the recursion is a loop over frames, which as
    numpy operations per frame grew faster than the length (``benchmarks/run.py``,
    "Measured").
    """
    B, T, S = L.shape
    delta = np.full((B, S, D), -np.inf)
    new = np.empty((B, S, D))
    back = np.zeros((T, B, S, D), dtype=np.int64)  # flat node s * D + d of the predecessor
    for b in range(B):
        for s in range(S):
            delta[b, s, 0] = L[b, 0, s]
    for t in range(1, T):
        for b in range(B):
            best, second = -1, -1
            for s in range(S):
                v = delta[b, s, D - 1]
                if best < 0 or v >= delta[b, best, D - 1]:
                    best, second = s, best
                elif second < 0 or v >= delta[b, second, D - 1]:
                    second = s
            for s in range(S):
                if S > 1:
                    source = second if s == best else best
                    leave = delta[b, source, D - 1] - penalty
                else:
                    source, leave = 0, -np.inf
                ptr = back[t, b, s]
                if D == 1:
                    if delta[b, s, 0] >= leave:
                        new[b, s, 0], ptr[0] = delta[b, s, 0], s * D
                    else:
                        new[b, s, 0], ptr[0] = leave, source * D
                else:
                    new[b, s, 0], ptr[0] = leave, source * D + (D - 1)
                    for d in range(1, D - 1):
                        new[b, s, d], ptr[d] = delta[b, s, d - 1], s * D + d - 1
                    grow, keep = delta[b, s, D - 2], delta[b, s, D - 1]
                    if keep >= grow:
                        new[b, s, D - 1], ptr[D - 1] = keep, s * D + (D - 1)
                    else:
                        new[b, s, D - 1], ptr[D - 1] = grow, s * D + (D - 2)
                for d in range(D):
                    new[b, s, d] += L[b, t, s]
        delta, new = new, delta
    # Every run must be complete at the end too: finish in an "at least D" node.
    for b in range(B):
        end = 0
        for s in range(1, S):
            if delta[b, s, D - 1] > delta[b, end, D - 1]:
                end = s
        score[b] = delta[b, end, D - 1]
        node = end * D + (D - 1)
        for t in range(T - 1, -1, -1):
            path[b, t] = node // D
            node = back[t, b, node // D, node % D]


def run_lengths(path: IntArray) -> IntArray:
    """(R,) lengths of the runs of equal consecutive entries of a (T,) path."""
    path = np.asarray(path)
    if path.size == 0:
        return np.zeros(0, dtype=np.int64)
    edges = np.flatnonzero(np.diff(path) != 0) + 1
    bounds = np.concatenate([[0], edges, [path.size]])
    return np.diff(bounds).astype(np.int64)
