"""The numba decorator: kernels still compile where no cache location is writable."""

from __future__ import annotations

import numba.core.caching as caching
import pytest

from retarget_framework.jit import jit


class _NoLocation(caching._CacheLocator):
    """A cache locator that never applies (a read-only install, no writable home)."""

    @classmethod
    def from_function(cls, py_func, py_file):  # type: ignore[no-untyped-def]
        return None


def test_kernels_compile_without_a_cache_location(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(caching.CacheImpl, "_locator_classes", [_NoLocation])

    def plus_one(x: float) -> float:
        return x + 1.0

    with pytest.raises(RuntimeError, match="no locator"):  # what numba does on its own
        import numba

        numba.njit(cache=True)(plus_one)
    assert jit(plus_one)(1.0) == 2.0
