"""Threading policy: the pipeline's stages run their math libraries on one thread.

Every stage works on small arrays (3×3 rotations, 14×14 normal equations, vectors of a
few thousand entries), where BLAS or OpenMP threads buy nothing; the cores go to the
solvers' worker processes instead. Library threads also cost those workers directly:
after each parallel call, OpenBLAS and OpenMP (torch's intra-op pool) keep their idle
threads spinning for a while, and on a 2-core machine a spinning thread next to two IK
workers takes a core: the solver's throughput and the next stage's time suffer
(``benchmarks/run.py``, "Measured", holds the figures).

Perception runs outside this policy (its models use their threads); a stage that wants
threads sets them inside (``reconstruction.threads``).
"""

from __future__ import annotations

import os
import sys
from contextlib import AbstractContextManager
from typing import Any

from threadpoolctl import ThreadpoolController

_found: tuple[int, ThreadpoolController] | None = None  # (modules imported, controller)


def _controller() -> ThreadpoolController:
    """The process's BLAS and OpenMP thread pools. Finding them scans every loaded
    library, too slow to repeat around every stage (``benchmarks/run.py``), so the result
    is kept until a new module is imported: the libraries arrive with extension modules
    (numpy, scipy, torch), and one loaded after the scan would otherwise keep its
    threads."""
    global _found
    imported = len(sys.modules)
    if _found is None or _found[0] != imported:
        _found = (imported, ThreadpoolController())
    return _found[1]


def single_threaded() -> AbstractContextManager[Any]:
    """Context in which this process's BLAS and OpenMP libraries run on one thread."""
    return _controller().limit(limits=1)


def no_blas_thread_pool() -> bool:
    """Before numpy loads (entry points call this first): OpenBLAS starts without worker
    threads (``OPENBLAS_NUM_THREADS=1`` unless the user set it); True if it took effect.

    :func:`single_threaded` already keeps the stages' BLAS on one thread, but the pool
    threads themselves are re-created by OpenBLAS in the parent after every fork (the
    solver's worker pool) and spin at birth, taking CPU from the stage after the IK, which
    then runs slower per frame on a long sequence than on a short one (the scaling
    workload of ``benchmarks/run.py``). Without the pool there is nothing to re-create.
    """
    if "numpy" in sys.modules or "OPENBLAS_NUM_THREADS" in os.environ:
        return False
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    return True
