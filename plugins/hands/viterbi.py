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

from typing import NamedTuple

import numpy as np

from retarget_framework.errors import ConfigError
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
    B, T, S = L.shape
    if T == 0:
        return np.zeros((B, 0), dtype=np.int64), np.zeros(B)
    D = int(min(min_dwell, T))
    # delta[b, s, d]: best score of a path ending in state s, having spent d+1 frames in it
    # (d = D-1 means "at least D").
    delta = np.full((B, S, D), -np.inf)
    delta[:, :, 0] = L[:, 0]
    back = np.zeros((T, B, S, D), dtype=np.int64)  # flat index s * D + d of the predecessor
    rows = np.arange(S)
    for t in range(1, T):
        new = np.full((B, S, D), -np.inf)
        ptr = np.zeros((B, S, D), dtype=np.int64)
        # Leaving a completed run: the best other state's "at least D" node, minus the penalty.
        done = delta[:, :, D - 1]  # (B, S)
        if S > 1:
            order = np.argsort(done, axis=1)[:, ::-1]
            best, second = order[:, :1], order[:, 1:2]
            leave_from = np.where(rows[None] == best, second, best)  # (B, S)
            leave = np.take_along_axis(done, leave_from, axis=1) - switch_penalty
        else:
            leave_from = np.zeros((B, S), dtype=np.int64)
            leave = np.full((B, S), -np.inf)
        if D == 1:
            take_stay = done >= leave
            new[:, :, 0] = np.where(take_stay, done, leave)
            ptr[:, :, 0] = np.where(take_stay, rows[None], leave_from) * D
        else:
            new[:, :, 0] = leave
            ptr[:, :, 0] = leave_from * D + (D - 1)
            if D > 2:
                new[:, :, 1 : D - 1] = delta[:, :, 0 : D - 2]
                ptr[:, :, 1 : D - 1] = rows[:, None] * D + np.arange(0, D - 2)[None]
            grow, keep = delta[:, :, D - 2], delta[:, :, D - 1]
            take_keep = keep >= grow
            new[:, :, D - 1] = np.where(take_keep, keep, grow)
            ptr[:, :, D - 1] = rows[None] * D + np.where(take_keep, D - 1, D - 2)
        delta = new + L[:, t][:, :, None]
        back[t] = ptr
    # Every run must be complete at the end too: finish in an "at least D" node.
    tables = np.arange(B)
    end = np.argmax(delta[:, :, D - 1], axis=1)
    score = delta[tables, end, D - 1]
    if not np.all(np.isfinite(score)):
        raise ValueError("no state path satisfies the dwell constraint with finite score")
    path = np.empty((B, T), dtype=np.int64)
    node = end * D + (D - 1)
    flat_back = back.reshape(T, B, S * D)
    for t in range(T - 1, -1, -1):
        path[:, t] = node // D
        node = flat_back[t, tables, node]
    return path, score


def run_lengths(path: IntArray) -> IntArray:
    """(R,) lengths of the runs of equal consecutive entries of a (T,) path."""
    path = np.asarray(path)
    if path.size == 0:
        return np.zeros(0, dtype=np.int64)
    edges = np.flatnonzero(np.diff(path) != 0) + 1
    bounds = np.concatenate([[0], edges, [path.size]])
    return np.diff(bounds).astype(np.int64)
