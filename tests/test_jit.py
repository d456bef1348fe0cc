"""The numba decorator: kernels still compile where no cache location is writable."""

from __future__ import annotations

import numba
import pytest

from retarget_framework.jit import jit


def test_kernels_compile_without_a_cache_location(monkeypatch: pytest.MonkeyPatch) -> None:
    # numba's own setting (NUMBA_CACHE_LOCATOR_CLASSES) limited to a locator that never
    # applies to a plain source file: no cache location at all, as on a read-only install
    # without a writable home.
    if not hasattr(numba.config, "CACHE_LOCATOR_CLASSES"):
        pytest.skip("this numba has no NUMBA_CACHE_LOCATOR_CLASSES setting")
    monkeypatch.setattr(numba.config, "CACHE_LOCATOR_CLASSES", "ZipCacheLocator")

    def plus_one(x: float) -> float:
        return x + 1.0

    with pytest.raises(RuntimeError, match="no locator"):  # what numba does on its own
        numba.njit(cache=True)(plus_one)
    assert jit(plus_one)(1.0) == 2.0
