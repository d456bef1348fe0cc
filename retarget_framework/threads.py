"""BLAS threading policy: the pipeline's linear algebra runs on one BLAS thread.

Every stage works on small arrays (3×3 rotations, 14×14 normal equations, vectors of a
few thousand entries), where BLAS threads buy nothing; the cores go to the solvers'
worker processes instead. Multi-threaded BLAS also costs those workers directly: after
each parallel call OpenBLAS keeps its idle threads spinning for a while, and on a 2-core
machine a spinning thread next to two IK workers took a whole core (measured on the demo:
the ``batched`` solver's two workers ran at 1,137 frames/s with the main process's BLAS
threads spinning, 2,113 without).
"""

from __future__ import annotations

import sys
from contextlib import AbstractContextManager
from typing import Any

from threadpoolctl import ThreadpoolController

_found: tuple[int, ThreadpoolController] | None = None  # (modules imported, controller)


def _controller() -> ThreadpoolController:
    """The process's BLAS thread pools. Finding them scans the loaded libraries (~2 ms
    with torch and Pinocchio loaded), so the result is kept until a new module is
    imported: BLAS libraries arrive with extension modules (numpy, scipy, torch), and a
    library loaded after the scan would otherwise keep its threads."""
    global _found
    imported = len(sys.modules)
    if _found is None or _found[0] != imported:
        _found = (imported, ThreadpoolController())
    return _found[1]


def single_threaded_blas() -> AbstractContextManager[Any]:
    """Context in which BLAS calls of this process run on one thread."""
    return _controller().limit(limits=1, user_api="blas")
