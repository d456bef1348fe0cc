"""The BLAS threading policy: one thread inside, the previous setting restored after."""

from __future__ import annotations

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

from retarget_framework.threads import single_threaded_blas


def _blas_threads() -> list[int]:
    return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]


def test_single_threaded_inside_and_restored_after() -> None:
    np.ones((64, 64)) @ np.ones((64, 64))  # numpy's BLAS is loaded
    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas_threads()
        assert before and all(n <= 2 for n in before)
        with single_threaded_blas():
            assert set(_blas_threads()) == {1}
        assert _blas_threads() == before


def test_the_engine_runs_its_stages_single_threaded(monkeypatch, tmp_path) -> None:
    """run_sequence enters the policy around every stage (a stage sees one BLAS thread)."""
    from retarget_framework import engine

    seen: list[list[int]] = []

    def fake_run(*args: object) -> dict:
        seen.append(_blas_threads())
        return {}

    monkeypatch.setattr(engine, "_run_sequence", fake_run)
    with threadpool_limits(limits=2, user_api="blas"):
        engine.run_sequence(None, None, None, tmp_path, {})  # type: ignore[arg-type]
    assert seen and set(seen[0]) == {1}
