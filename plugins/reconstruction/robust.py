"""The robust loss ρ of the unified objective (eq. 4): the one definition of each loss.

ρ acts on a normalised squared residual ``s = |r|² / σ²`` (``s = 1`` is one typical
error): ``cauchy`` ``log(1 + s)``; ``huber`` the Huber loss of ``|r| / σ`` with threshold
1, written in ``s`` (``s`` up to 1, then ``2 √s − 1``); ``l2`` ``s`` itself.

:func:`rho` is written in numpy ufuncs with no branch on ``s``, so the one definition
serves both callers: compiled, on one float, inside the landmark kernels
(:mod:`.unified_terms`), and as numpy, on whole arrays, for the terms computed with numpy
(:func:`rho_array`). The array form is not a compiled loop because numba's ``log1p`` and
numpy's differ in the last bit for some arguments, and the unified optimiser's fixed
iteration budget carries such a difference into the reconstructed motion.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from retarget_framework.jit import jit

ROBUST_CODES = {"cauchy": 0, "huber": 1, "l2": 2}  # option name -> the code kernels take


@jit
def rho(s: Any, code: int) -> tuple[Any, Any]:
    """ρ(s) and dρ/ds of the loss ``code`` (:data:`ROBUST_CODES`), for a float ``s`` or,
    uncompiled, an array (the slope of ``l2`` is then the scalar 1, which broadcasts)."""
    if code == 0:
        return np.log1p(s), 1.0 / (1.0 + s)
    if code == 1:
        # root = 1 up to s = 1, where s ≤ 2 root − 1 = 1; past it 2 √s − 1 < s, in
        # floating point too, so the minimum is the branch on s ≤ 1 bit for bit.
        root = np.sqrt(np.maximum(s, 1.0))
        return np.minimum(s, 2.0 * root - 1.0), 1.0 / root
    return s, 1.0


# The definition above as plain Python (numba keeps it as ``py_func``), for arrays.
_rho_numpy: Callable[[Any, int], tuple[Any, Any]] = getattr(rho, "py_func", rho)


def rho_array(s: np.ndarray, code: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rho` of every entry of ``s`` (any shape), evaluated by numpy: (ρ(s), dρ/ds)."""
    s = np.asarray(s, dtype=np.float64)
    value, slope = _rho_numpy(s, int(code))
    return np.array(value), np.array(np.broadcast_to(slope, s.shape))  # fresh, writable
