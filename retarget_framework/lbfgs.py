"""L-BFGS with a strong-Wolfe line search on numpy vectors.

A line-for-line port of ``torch.optim.LBFGS`` (``line_search_fn="strong_wolfe"``, one
parameter vector, ``lr`` = 1 by default), which is what the reconstruction stages used:
the iterates are the same up to floating-point summation order (the test runs both on
the same problems). The objective is a function ``x -> (value, gradient)``, so a caller
whose value and gradient come from compiled kernels pays no autograd or per-tensor
overhead: at ~130 evaluations of a few-thousand-variable objective, that overhead was
much of the reconstruction's time (``benchmarks/reconstruction.py``, "Measured").

Why a port and not ``scipy.optimize.minimize(method="L-BFGS-B", jac=True)``, which takes
the same callable: ``benchmarks/lbfgs.py`` runs the unified reconstruction with each under
the same iteration and evaluation budget. They reach the same objective (on the demo,
14.590 and 49.37 per frame after the two stages with the port, 14.590 and 49.36 with
scipy) and the same reconstruction errors, but L-BFGS-B's own work per iteration, which
carries its machinery for bounds when there are none, is about twice this port's: the
demo's reconstruction was about a fifth slower in CPU time (8.8 s against 7.4 s; that
script's "Measured" holds the figures). And the port takes torch's iterates, so the
results made with ``torch.optim.LBFGS`` stay as they were; scipy's iterates differ, so
every reconstruction would move slightly with it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from retarget_framework.jit import jit
from retarget_framework.types import FloatArray

Objective = Callable[[FloatArray], tuple[float, FloatArray]]

CURVATURE_MIN = 1e-10  # a step pair enters the history only if yᵀs exceeds this


@dataclass(frozen=True)
class LBFGSResult:
    x: FloatArray  # the final iterate
    value: float  # the objective there
    start_value: float  # the objective at the start
    evaluations: int


def _cubic_interpolate(
    x1: float,
    f1: float,
    g1: float,
    x2: float,
    f2: float,
    g2: float,
    bounds: tuple[float, float] | None = None,
) -> float:
    """Minimiser of the cubic through (x1, f1, g1) and (x2, f2, g2), within ``bounds``."""
    if bounds is not None:
        xmin_bound, xmax_bound = bounds
    else:
        xmin_bound, xmax_bound = (x1, x2) if x1 <= x2 else (x2, x1)
    d1 = g1 + g2 - 3 * (f1 - f2) / (x1 - x2)
    d2_square = d1**2 - g1 * g2
    if d2_square >= 0:
        d2 = math.sqrt(d2_square)
        if x1 <= x2:
            min_pos = x2 - (x2 - x1) * ((g2 + d2 - d1) / (g2 - g1 + 2 * d2))
        else:
            min_pos = x1 - (x1 - x2) * ((g1 + d2 - d1) / (g1 - g2 + 2 * d2))
        return min(max(min_pos, xmin_bound), xmax_bound)
    return (xmin_bound + xmax_bound) / 2.0


def _strong_wolfe(
    fun: Objective,
    x: FloatArray,
    t: float,
    d: FloatArray,
    f: float,
    g: FloatArray,
    gtd: float,
    c1: float = 1e-4,
    c2: float = 0.9,
    tolerance_change: float = 1e-9,
    max_ls: int = 25,
) -> tuple[float, FloatArray, float, int]:
    """Step t along d from x satisfying the strong Wolfe conditions (torch's bracketing
    and zoom); (value, gradient, t, evaluations)."""
    d_norm = float(np.max(np.abs(d)))
    f_new, g_new = fun(x + t * d)
    ls_func_evals = 1
    gtd_new = float(g_new @ d)
    t_prev, f_prev, g_prev, gtd_prev = 0.0, f, g, gtd
    done = False
    ls_iter = 0
    bracket: list[float] = []
    bracket_f: list[float] = []
    bracket_g: list[FloatArray] = []
    bracket_gtd: list[float] = []
    while ls_iter < max_ls:
        if f_new > (f + c1 * t * gtd) or (ls_iter > 1 and f_new >= f_prev):
            bracket, bracket_f = [t_prev, t], [f_prev, f_new]
            bracket_g, bracket_gtd = [g_prev, g_new], [gtd_prev, gtd_new]
            break
        if abs(gtd_new) <= -c2 * gtd:
            bracket, bracket_f, bracket_g = [t], [f_new], [g_new]
            done = True
            break
        if gtd_new >= 0:
            bracket, bracket_f = [t_prev, t], [f_prev, f_new]
            bracket_g, bracket_gtd = [g_prev, g_new], [gtd_prev, gtd_new]
            break
        # Interpolate (extrapolate) within [t + 1% of the last step, 10 t].
        min_step = t + 0.01 * (t - t_prev)
        max_step = t * 10
        tmp = t
        t = _cubic_interpolate(
            t_prev, f_prev, gtd_prev, t, f_new, gtd_new, bounds=(min_step, max_step)
        )
        t_prev, f_prev, g_prev, gtd_prev = tmp, f_new, g_new, gtd_new
        f_new, g_new = fun(x + t * d)
        ls_func_evals += 1
        gtd_new = float(g_new @ d)
        ls_iter += 1
    if ls_iter == max_ls:
        bracket, bracket_f, bracket_g = [0.0, t], [f, f_new], [g, g_new]
    # Zoom: shrink the bracket until the point satisfies the conditions.
    insuf_progress = False
    low_pos, high_pos = (0, 1) if bracket_f[0] <= bracket_f[-1] else (1, 0)
    while not done and ls_iter < max_ls:
        if abs(bracket[1] - bracket[0]) * d_norm < tolerance_change:
            break
        t = _cubic_interpolate(
            bracket[0], bracket_f[0], bracket_gtd[0], bracket[1], bracket_f[1], bracket_gtd[1]
        )
        # Keep t at least 10% of the bracket away from its ends.
        eps = 0.1 * (max(bracket) - min(bracket))
        if min(max(bracket) - t, t - min(bracket)) < eps:
            if insuf_progress or t >= max(bracket) or t <= min(bracket):
                if abs(t - max(bracket)) < abs(t - min(bracket)):
                    t = max(bracket) - eps
                else:
                    t = min(bracket) + eps
                insuf_progress = False
            else:
                insuf_progress = True
        else:
            insuf_progress = False
        f_new, g_new = fun(x + t * d)
        ls_func_evals += 1
        gtd_new = float(g_new @ d)
        ls_iter += 1
        if f_new > (f + c1 * t * gtd) or f_new >= bracket_f[low_pos]:
            bracket[high_pos], bracket_f[high_pos] = t, f_new
            bracket_g[high_pos], bracket_gtd[high_pos] = g_new, gtd_new
            low_pos, high_pos = (0, 1) if bracket_f[0] <= bracket_f[1] else (1, 0)
        else:
            if abs(gtd_new) <= -c2 * gtd:
                done = True
            elif gtd_new * (bracket[high_pos] - bracket[low_pos]) >= 0:
                bracket[high_pos], bracket_f[high_pos] = bracket[low_pos], bracket_f[low_pos]
                bracket_g[high_pos] = bracket_g[low_pos]
                bracket_gtd[high_pos] = bracket_gtd[low_pos]
            bracket[low_pos], bracket_f[low_pos] = t, f_new
            bracket_g[low_pos], bracket_gtd[low_pos] = g_new, gtd_new
    return bracket_f[low_pos], bracket_g[low_pos], bracket[low_pos], ls_func_evals


@jit
def _two_loop(
    g: FloatArray, S: FloatArray, Y: FloatArray, ro: FloatArray, al: FloatArray,
    head: int, count: int, H_diag: float, d: FloatArray,
) -> None:  # fmt: skip
    """d = -H g by the two-loop recursion over the ``count`` pairs (s, y) of the ring
    buffer S, Y (history, n) starting at slot ``head`` (oldest first)."""
    h, n = S.shape
    q = -g
    for i in range(count - 1, -1, -1):
        k = (head + i) % h
        dot = 0.0
        for j in range(n):
            dot += S[k, j] * q[j]
        al[i] = dot * ro[k]
        for j in range(n):
            q[j] -= al[i] * Y[k, j]
    for j in range(n):
        d[j] = q[j] * H_diag
    for i in range(count):
        k = (head + i) % h
        dot = 0.0
        for j in range(n):
            dot += Y[k, j] * d[j]
        be = dot * ro[k]
        for j in range(n):
            d[j] += (al[i] - be) * S[k, j]


def minimize(
    fun: Objective,
    x0: FloatArray,
    max_iter: int = 20,
    max_eval: int | None = None,
    history_size: int = 100,
    tolerance_grad: float = 1e-7,
    tolerance_change: float = 1e-9,
    lr: float = 1.0,
) -> LBFGSResult:
    """One ``torch.optim.LBFGS(...).step(closure)`` with the strong-Wolfe line search,
    from x0 (n,) (same arguments and defaults)."""
    if max_eval is None:
        max_eval = max_iter * 5 // 4
    x = np.array(x0, dtype=np.float64)
    loss, flat_grad = fun(x)
    start = loss
    current_evals = 1
    if np.max(np.abs(flat_grad), initial=0.0) <= tolerance_grad:
        return LBFGSResult(x, loss, start, current_evals)
    # The history as a ring buffer (torch keeps lists and pops the oldest pair).
    n = x.size
    S, Y = np.empty((history_size, n)), np.empty((history_size, n))
    ro, al = np.empty(history_size), np.empty(history_size)
    head = count = 0  # slot of the oldest pair; pairs held
    H_diag = 1.0
    d = -flat_grad
    t = 0.0
    prev_flat_grad = flat_grad
    n_iter = 0
    while n_iter < max_iter:
        n_iter += 1
        if n_iter == 1:
            d = -flat_grad
        else:
            y = flat_grad - prev_flat_grad
            s = d * t
            ys = float(y @ s)
            if ys > CURVATURE_MIN:
                if count == history_size:
                    slot, head = head, (head + 1) % history_size
                else:
                    slot, count = (head + count) % history_size, count + 1
                S[slot], Y[slot], ro[slot] = s, y, 1.0 / ys
                H_diag = ys / float(y @ y)
            d = np.empty(n)
            _two_loop(flat_grad, S, Y, ro, al, head, count, H_diag, d)
        prev_flat_grad = flat_grad.copy()
        prev_loss = loss
        t = min(1.0, 1.0 / float(np.sum(np.abs(flat_grad)))) * lr if n_iter == 1 else lr
        gtd = float(flat_grad @ d)
        if gtd > -tolerance_change:
            break
        loss, flat_grad, t, ls_func_evals = _strong_wolfe(
            fun, x, t, d, loss, flat_grad, gtd, max_ls=max_eval - current_evals
        )
        x = x + t * d
        opt_cond = np.max(np.abs(flat_grad)) <= tolerance_grad
        current_evals += ls_func_evals
        if n_iter == max_iter or current_evals >= max_eval or opt_cond:
            break
        if np.max(np.abs(d * t)) <= tolerance_change or abs(loss - prev_loss) < tolerance_change:
            break
    return LBFGSResult(x, loss, start, current_evals)
