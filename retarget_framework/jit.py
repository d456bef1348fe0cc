"""The project's numba decorators for compiled kernels.

Kernels are compiled on first use and cached on disk in the user's cache directory
(:func:`~retarget_framework.io.user_cache_dir`: ``$RETARGET_KERNEL_CACHE``, else
``$XDG_CACHE_HOME/retarget-framework/kernels``, else ``~/.cache/...``; numba's own
``NUMBA_CACHE_DIR`` still wins when set), never inside the installed source tree (a
read-only or shared install, a wheel, an editable checkout under version control), so
only the first run on a machine pays the compilation; later processes load them in well
under a second. ``nogil`` lets callers run kernels in
threads; ``error_model="numpy"`` gives IEEE results (inf/nan) instead of exceptions on
division by zero, like numpy.

Cache freshness. numba keys a cached kernel on its own source file only, so a kernel
that calls or inlines a compiled function of another module would keep the old machine
code after that module changes (numba documents this limitation). Here the key of a
kernel also covers every kernel module (a ``.py`` file using these decorators) of its
top-level package and of ``retarget_framework``: editing or upgrading any of them
recompiles the kernels that might depend on it.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

import numba
import numba.core.caching as caching
import numba.core.event

F = TypeVar("F", bound=Callable[..., Any])

KERNEL_MARKER = "@jit"  # a module whose source holds this defines kernels (@jit, @jit_inline)
_OURS: set[tuple[str, str]] = set()  # (module, qualname) of the functions decorated here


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
    _OURS.add((fn.__module__, fn.__qualname__))
    try:
        return cast(F, numba.njit(cache=True, nogil=True, error_model="numpy", **options)(fn))
    except RuntimeError:
        return cast(F, numba.njit(cache=False, nogil=True, error_model="numpy", **options)(fn))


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


def _covering(base: type) -> type:
    """``base`` (a numba cache locator) for the functions decorated here, with the
    source stamp extended by :func:`dependency_stamp`."""

    class Locator(base):
        def __init__(self, py_func: Callable[..., Any], py_file: str) -> None:
            super().__init__(py_func, py_file)
            self._module = py_func.__module__

        def get_source_stamp(self) -> Any:
            return (super().get_source_stamp(), dependency_stamp(self._module))

        @classmethod
        def from_function(cls, py_func: Callable[..., Any], py_file: str) -> Any:
            if (py_func.__module__, py_func.__qualname__) not in _OURS:
                return None  # another library's function: numba's own locators
            return super().from_function(py_func, py_file)

    Locator.__name__ = Locator.__qualname__ = f"Covering{base.__name__}"
    Locator.covering = True
    return Locator


KERNEL_CACHE_ENV = "RETARGET_KERNEL_CACHE"  # where compiled kernels go (a directory)
KERNEL_CACHE_NAME = "retarget-framework/kernels"


class ProductCacheLocator(caching.UserWideCacheLocator):
    """numba's user-wide locator, in this product's cache directory."""

    def __init__(self, py_func: Callable[..., Any], py_file: str) -> None:
        from retarget_framework.io import user_cache_dir

        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        root = user_cache_dir(KERNEL_CACHE_NAME, KERNEL_CACHE_ENV)
        self._cache_path = os.path.join(str(root), self.get_suitable_cache_subpath(py_file))


def kernel_cache_dir() -> Path:
    """Where compiled kernels are cached (``NUMBA_CACHE_DIR`` when set, else the
    product's directory); nothing is created."""
    from retarget_framework.io import user_cache_dir

    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"]).expanduser()
    return user_cache_dir(KERNEL_CACHE_NAME, KERNEL_CACHE_ENV, create=False)


def kernel_cache_is_empty() -> bool:
    """True before the first run on a machine (or after the cache was cleared): that run
    compiles every kernel it uses."""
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


def _install_locators() -> None:
    """Put the covering locators first: numba's ``NUMBA_CACHE_DIR`` when the user set it,
    then the product's cache directory (unless the user chose the locators with
    ``NUMBA_CACHE_LOCATOR_CLASSES``)."""
    classes: list[Any] = caching.CacheImpl._locator_classes
    if os.environ.get("NUMBA_CACHE_LOCATOR_CLASSES") or any(
        getattr(c, "covering", False) for c in classes
    ):
        return
    classes[:0] = [_covering(b) for b in (caching.UserProvidedCacheLocator, ProductCacheLocator)]


_install_locators()
