"""The threading policy: BLAS and OpenMP on one thread inside, the previous setting
restored after."""

from __future__ import annotations

import numpy as np
import torch
from threadpoolctl import threadpool_info, threadpool_limits

from retarget_framework.threads import single_threaded


def _threads() -> dict[str, list[int]]:
    pools: dict[str, list[int]] = {}
    for p in threadpool_info():
        pools.setdefault(p["user_api"], []).append(p["num_threads"])
    return pools


def test_single_threaded_inside_and_restored_after() -> None:
    np.ones((64, 64)) @ np.ones((64, 64))  # numpy's BLAS is loaded
    torch.ones(64, 64) @ torch.ones(64, 64)  # and torch's OpenMP
    with threadpool_limits(limits=2):
        before = _threads()
        assert before.get("blas") and before.get("openmp")
        with single_threaded():
            inside = _threads()
            assert {n for pools in inside.values() for n in pools} == {1}
            assert torch.get_num_threads() == 1
        assert _threads() == before


def _python(code: str, **env: str) -> str:
    import os
    import subprocess
    import sys

    base = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS",)}
    done = subprocess.run(
        [sys.executable, "-c", code], env={**base, **env}, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


PROBE = """
from retarget_framework.threads import no_blas_thread_pool
took = no_blas_thread_pool()
import numpy
from threadpoolctl import threadpool_info
print(took, sorted({p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"}))
"""


def test_entry_points_start_openblas_without_a_thread_pool() -> None:
    assert _python(PROBE) == "True [1]"
    # A user's setting wins, and once numpy is loaded the call changes nothing.
    assert _python(PROBE, OPENBLAS_NUM_THREADS="2") == "False [2]"
    late = "import numpy\n" + PROBE
    assert _python(late).startswith("False")
