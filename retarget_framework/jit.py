"""The project's numba decorators for compiled kernels.

Kernels are compiled on first use and cached on disk in the user's cache directory
(:func:`~retarget_framework.io.user_cache_dir`: ``$RETARGET_KERNEL_CACHE``, else
``$XDG_CACHE_HOME/retarget-framework/kernels``, else ``~/.cache/...``; numba's own
``NUMBA_CACHE_DIR`` is used instead when set), never inside the installed source tree (a
read-only or shared install, a wheel, an editable checkout under version control), so
only the first run on a machine pays the compilation; later processes load them in well
under a second. ``nogil`` lets callers run kernels in
threads; ``error_model="numpy"`` gives IEEE results (inf/nan) instead of exceptions on
division by zero, like numpy.

Cache freshness. numba keys a cached kernel on its own source file only, so a kernel
that calls or inlines a compiled function of another module would keep the old machine
code after that module changes (numba documents this limitation). Here every kernel is
cached in a sub-directory named by a digest of every kernel module (a ``.py`` file using
these decorators) of its top-level package and of ``retarget_framework``, and of numba's
version: editing or upgrading any of them starts a new directory, so the kernels that
might depend on it are compiled again. The location goes to numba through its supported
setting, ``numba.config.CACHE_DIR`` (the ``NUMBA_CACHE_DIR`` variable), for the moment of
the decoration, when numba reads it; no numba internals are touched. Directories of older
sources are pruned (:data:`KEPT_SOURCE_DIRS` are kept).
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import logging
import os
import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

import numba
import numba.core.config
import numba.core.event

F = TypeVar("F", bound=Callable[..., Any])

log = logging.getLogger(__name__)

KERNEL_MARKER = "@jit"  # a module whose source holds this defines kernels (@jit, @jit_inline)
KERNEL_CACHE_ENV = "RETARGET_KERNEL_CACHE"  # where compiled kernels go (a directory)
KERNEL_CACHE_NAME = "retarget-framework/kernels"
SOURCE_DIR_PREFIX = "src-"  # a cache sub-directory per digest of the kernel sources
KEPT_SOURCE_DIRS = 4  # the newest source directories kept (other checkouts, a downgrade)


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
    counting, which for a helper taking a dozen arrays was most of the batched solver's
    per-row cost (``benchmarks/run.py``, "Measured"). Inlined, those counts are gone.
    Still callable from Python.
    """
    return _compile(fn, inline="always")


def _compile(fn: F, **options: Any) -> F:
    config: Any = numba.core.config  # CACHE_DIR is set from NUMBA_CACHE_DIR at import
    previous = config.CACHE_DIR
    # numba reads the location when the decorator enables caching: set for that call only.
    config.CACHE_DIR = str(_source_dir(fn.__module__)) if _cache_root() is not None else ""
    try:
        return cast(F, numba.njit(cache=True, nogil=True, error_model="numpy", **options)(fn))
    except RuntimeError:
        return cast(F, numba.njit(cache=False, nogil=True, error_model="numpy", **options)(fn))
    finally:
        config.CACHE_DIR = previous


# -- cache freshness ---------------------------------------------------------------------
def _package_root(module: str) -> Path | None:
    """The directory of ``module``'s top-level package (None for a lone module)."""
    top = sys.modules.get(module.split(".")[0]) or importlib.import_module(module.split(".")[0])
    paths = list(getattr(top, "__path__", []))
    return Path(paths[0]) if paths else None


@functools.cache
def _package_stamp(root: Path) -> str:
    """Digest of the path, size and modification time of every kernel module under
    ``root``."""
    digest = hashlib.sha1()
    for path in sorted(root.rglob("*.py")):
        try:
            if KERNEL_MARKER not in path.read_text(encoding="utf-8", errors="ignore"):
                continue
            st = path.stat()
        except OSError:
            continue
        digest.update(f"{path}:{st.st_size}:{st.st_mtime_ns};".encode())
    return digest.hexdigest()


def dependency_stamp(module: str) -> tuple[str, ...]:
    """The part of a kernel's cache key beyond its own file (see the module docstring)."""
    roots = {Path(__file__).parent}
    own = _package_root(module)
    if own is not None:
        roots.add(own)
    return tuple(_package_stamp(r) for r in sorted(roots))


@functools.cache
def _cache_root() -> Path | None:
    """The directory every source directory lives in: ``NUMBA_CACHE_DIR`` when the user set
    it, else the product's cache directory; None when no writable place exists (kernels
    are then compiled in memory in every process)."""
    from retarget_framework.errors import RetargetError
    from retarget_framework.io import user_cache_dir

    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        return Path(user).expanduser()
    try:
        return user_cache_dir(KERNEL_CACHE_NAME, KERNEL_CACHE_ENV)
    except RetargetError:
        return None


def source_dir_name(module: str) -> str:
    """The cache sub-directory of ``module``'s kernels: a digest of what they may depend
    on (:func:`dependency_stamp`) and of numba's version."""
    digest = hashlib.sha1(repr((numba.__version__, dependency_stamp(module))).encode())
    return SOURCE_DIR_PREFIX + digest.hexdigest()[:16]


@functools.cache
def _source_dir(module: str) -> Path:
    root = _cache_root()
    assert root is not None
    path = root / source_dir_name(module)
    if not path.is_dir():
        _prune(root)
    return path


def _prune(root: Path) -> None:
    """Remove all but the :data:`KEPT_SOURCE_DIRS` - 1 newest source directories, before a
    new one is started (each code change or upgrade starts one). A directory another
    process still reads is only a cache: numba compiles what it cannot load."""
    try:
        dirs = [d for d in root.glob(SOURCE_DIR_PREFIX + "*") if d.is_dir()]
        dirs.sort(key=lambda d: d.stat().st_mtime, reverse=True)
    except OSError:
        return
    for stale in dirs[KEPT_SOURCE_DIRS - 1 :]:
        shutil.rmtree(stale, ignore_errors=True)
        log.debug("removed the kernel cache of older sources %s", stale)


def kernel_cache_dir() -> Path:
    """Where this installation's compiled kernels are cached (``NUMBA_CACHE_DIR`` when set,
    else the product's directory, in the sub-directory of the current sources); nothing
    is created."""
    from retarget_framework.io import user_cache_dir

    user = os.environ.get("NUMBA_CACHE_DIR")
    root = (
        Path(user).expanduser()
        if user
        else user_cache_dir(KERNEL_CACHE_NAME, KERNEL_CACHE_ENV, create=False)
    )
    return root / source_dir_name(__name__)


def kernel_cache_is_empty() -> bool:
    """True before the first run on a machine (or after the cache was cleared, or the
    sources changed): that run compiles every kernel it uses."""
    root = kernel_cache_dir()
    return not (root.is_dir() and any(root.rglob("*.nbi")))


COMPILE_REPORT_S = 5.0  # seconds between the first-run compilation's progress lines


class CompileProgress(numba.core.event.Listener):
    """Progress of kernel compilation in this process: a log line when the first kernel
    starts compiling and then at most every :data:`COMPILE_REPORT_S` seconds as kernels
    finish ("compiling kernels, first run only: 12 built in 10 s"). numba sends its
    ``numba:compile`` event only for a real compilation (a kernel loaded from the cache
    sends none), so a warm run says nothing. Nested compilations (a kernel's callees)
    count once, with their caller."""

    def __init__(self, log_line: Callable[[str], None]) -> None:
        self.log_line = log_line
        self.depth = 0
        self.built = 0
        self.started: float | None = None
        self.reported = 0.0
        self.pid = os.getpid()  # a forked helper inherits the listener: its lines say so

    def _say(self, text: str) -> None:
        helper = os.getpid() != self.pid
        self.log_line(
            text.replace("compiling kernels", "compiling the solver's kernels in the background")
            if helper
            else text
        )

    def on_start(self, event: Any) -> None:
        import time

        if self.started is None:
            self.started = self.reported = time.perf_counter()
            self._say("compiling kernels, first run only (later runs load them)")
        self.depth += 1

    def on_end(self, event: Any) -> None:
        import time

        self.depth = max(self.depth - 1, 0)
        if self.depth:
            return
        self.built += 1
        now = time.perf_counter()
        if self.started is not None and now - self.reported >= COMPILE_REPORT_S:
            self.reported = now
            self._say(
                f"compiling kernels, first run only: {self.built} built in "
                f"{now - self.started:.0f} s"
            )


def announce_compilation(log_line: Callable[[str], None]) -> CompileProgress:
    """Register a :class:`CompileProgress` for this process (the CLI does, when the
    kernel cache is empty) and return it."""
    progress = CompileProgress(log_line)
    numba.core.event.register("numba:compile", progress)
    return progress
