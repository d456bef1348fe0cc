"""Kernel caches go stale with nothing they depend on: a kernel that inlines a helper
from another module is recompiled when that module changes (plain numba would load the
old machine code, keyed on the caller's file alone)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

from retarget_framework.jit import KERNEL_CACHE_ENV

HELPER = """
from retarget_framework.jit import jit_inline


@jit_inline
def step(x):
    return x + {increment}
"""
KERNEL = """
from retarget_framework.jit import jit
from kernelpkg.helper import step


@jit
def twice(x):
    return step(step(x))
"""


def _run(root: Path) -> str:
    env = {**os.environ, "PYTHONPATH": str(root), KERNEL_CACHE_ENV: str(root / "cache")}
    env.pop("NUMBA_CACHE_DIR", None)
    code = "from kernelpkg.kernel import twice; print(twice(1.0))"
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    return done.stdout.strip()


def test_editing_an_inlined_helper_recompiles_its_callers(tmp_path: Path) -> None:
    pkg = tmp_path / "kernelpkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "kernel.py").write_text(textwrap.dedent(KERNEL))
    helper = pkg / "helper.py"
    helper.write_text(textwrap.dedent(HELPER.format(increment="1.0")))
    assert _run(tmp_path) == "3.0"
    # Cached in the product's cache directory, never beside the source.
    assert list((tmp_path / "cache").rglob("kernel.twice-*.nbi")), "the kernel was cached"
    assert not list(pkg.rglob("*.nbi")), "a kernel cache was written into the source tree"
    assert _run(tmp_path) == "3.0"  # loaded from the cache
    helper.write_text(textwrap.dedent(HELPER.format(increment="10.0")))
    stat = helper.stat()
    os.utime(helper, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
    assert _run(tmp_path) == "21.0"  # kernel.py is unchanged; its cache is not used


def test_the_cache_location_and_its_first_run_check(tmp_path: Path, monkeypatch) -> None:
    from retarget_framework.jit import kernel_cache_dir, kernel_cache_is_empty, source_dir_name

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv(KERNEL_CACHE_ENV, str(tmp_path / "kernels"))
    current = tmp_path / "kernels" / source_dir_name("retarget_framework.jit")
    assert kernel_cache_dir() == current
    assert kernel_cache_is_empty()  # no directory yet
    (current / "pkg").mkdir(parents=True)
    assert kernel_cache_is_empty()  # a directory without kernels
    stale = tmp_path / "kernels" / "src-0123456789abcdef" / "pkg"
    stale.mkdir(parents=True)
    (stale / "mod.fn-1.py311.nbi").write_bytes(b"")
    assert kernel_cache_is_empty(), "kernels of other sources are not this run's"
    (current / "pkg" / "mod.fn-1.py311.nbi").write_bytes(b"")
    assert not kernel_cache_is_empty()
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    assert kernel_cache_dir().parent == tmp_path / "numba"  # numba's own variable wins


def test_older_source_directories_are_pruned_when_new_sources_start_one(
    tmp_path: Path,
) -> None:
    pkg = tmp_path / "kernelpkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "kernel.py").write_text(textwrap.dedent(KERNEL))
    helper = pkg / "helper.py"
    cache = tmp_path / "cache"
    for i in range(6):
        helper.write_text(textwrap.dedent(HELPER.format(increment=f"{i}.0")))
        stat = helper.stat()
        os.utime(helper, ns=(stat.st_atime_ns, stat.st_mtime_ns + (i + 1) * 10**9))
        assert _run(tmp_path) == f"{1.0 + 2 * i}"
    kept = sorted(d.name for d in cache.glob("src-*"))
    # kernelpkg's kernels and retarget_framework's own (none compiled here) share a root;
    # only the newest few source directories of the six stay.
    assert 1 <= len(kept) <= 4, kept


def test_compilation_progress_reports_compiles_and_nothing_for_cached_kernels() -> None:
    """numba sends numba:compile only for a real compilation: the listener counts
    top-level compilations (nested callees with their caller) and logs a first line."""
    import numba

    from retarget_framework.jit import CompileProgress

    lines: list[str] = []
    progress = CompileProgress(lines.append)
    numba.core.event.register("numba:compile", progress)
    try:

        @numba.njit
        def inner(x):
            return x + 1

        @numba.njit
        def outer(x):
            return inner(x) * 2

        assert outer(1) == 4
        assert outer(2) == 6  # already compiled for int: no event
    finally:
        numba.core.event.unregister("numba:compile", progress)
    assert progress.built == 1 and progress.depth == 0
    assert lines == ["compiling kernels, first run only (later runs load them)"]
