"""The project's numba decorator for compiled kernels.

Kernels are compiled on first use and cached on disk next to their module (numba falls
back to a user-wide cache directory where that is not writable), so only the first run
on a machine pays the compilation (about 10 s for the rig); later processes load them in
well under a second. ``nogil`` lets callers run kernels in threads; ``error_model="numpy"``
gives IEEE results (inf/nan) instead of exceptions on division by zero, like numpy.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba

F = TypeVar("F", bound=Callable[..., Any])


def jit(fn: F) -> F:
    """``fn`` compiled in nopython mode (typed as ``fn`` for mypy).

    Without any writable cache location (a read-only install and no writable home
    directory) numba refuses ``cache=True`` when the function is decorated; the kernel is
    then compiled in memory in every process instead of failing the import.
    """
    return _compile(fn)


def jit_inline(fn: F) -> F:
    """:func:`jit`, and inlined (numba IR level) into the compiled functions that call it.

    For small helpers called per row of a kernel: a call between compiled functions
    passes every array argument (and each array in a tuple argument) with reference
    counting, ~0.5 µs for a helper taking a dozen arrays, which was most of the batched
    solver's per-row cost. Inlined, those counts are gone. Still callable from Python.
    """
    return _compile(fn, inline="always")


def _compile(fn: F, **options: Any) -> F:
    try:
        return cast(F, numba.njit(cache=True, nogil=True, error_model="numpy", **options)(fn))
    except RuntimeError:
        return cast(F, numba.njit(cache=False, nogil=True, error_model="numpy", **options)(fn))
