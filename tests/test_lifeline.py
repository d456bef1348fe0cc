"""Forked IK workers end with their parent (``retarget_framework.lifeline``).

- The kernel's watch (``PR_SET_PDEATHSIG``) ends a worker whose parent is killed even
  while the worker holds the GIL in native code, where no Python thread can run.
- Without it (a pool forked from another thread, or not Linux), the watchdog thread ends
  an orphan once ``os.getppid()`` changes.
- An interrupted solve stops its workers at once instead of waiting for their chunks.

The end-to-end case, ``retarget`` killed by SIGINT, SIGTERM and SIGKILL with a worker
pool, is in ``tests/test_faults.py``.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from retarget_framework.ik.parallel import ChunkedIKSolver
from retarget_framework.lifeline import PARENT_POLL_S

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
GONE_TIMEOUT_S = 5.0  # [s] a loaded CI machine: the watchdog polls every PARENT_POLL_S
CHUNK_S = 30.0  # [s] a chunk far longer than any wait the tests allow


def _alive(pid: int) -> bool:
    """``pid`` exists and is not a zombie (an orphan's zombie waits for PID 1 to reap it)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _wait_gone(pid: int, timeout_s: float = GONE_TIMEOUT_S) -> float | None:
    """Seconds until ``pid`` is gone, or None if it outlived ``timeout_s``."""
    start = time.monotonic()
    while time.monotonic() - start < timeout_s:
        if not _alive(pid):
            return time.monotonic() - start
        time.sleep(0.02)
    return None


# A parent that forks one worker with a lifeline, prints the worker's pid, and waits to
# be killed. The worker either sleeps (the watchdog can run) or matches a regular
# expression with exponential backtracking: the regex engine holds the GIL throughout,
# so only the kernel can end it.
_PARENT = textwrap.dedent(
    """
    import multiprocessing, os, re, sys, time
    from retarget_framework.lifeline import Lifeline

    kernel_watch, busy = sys.argv[1] == "kernel", sys.argv[2] == "busy"
    context = multiprocessing.get_context("fork")
    lifeline = Lifeline(os.getpid(), context.Event(), kernel_watch)

    def work():
        lifeline.attach()
        print("attached", flush=True)
        if busy:
            re.match(r"(a+)+$", "a" * 64 + "b")
        time.sleep(600)

    worker = context.Process(target=work)
    worker.start()
    print(worker.pid, flush=True)
    time.sleep(600)
    """
)


def _orphan_dies(kernel_watch: bool, busy: bool) -> tuple[float | None, int]:
    parent = subprocess.Popen(
        [
            sys.executable,
            "-c",
            _PARENT,
            "kernel" if kernel_watch else "watchdog",
            "busy" if busy else "idle",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert parent.stdout is not None
    worker = int(parent.stdout.readline())
    assert parent.stdout.readline().strip() == "attached"
    try:
        assert _alive(worker)
        parent.kill()
        parent.wait(timeout=30)
        return _wait_gone(worker), worker
    finally:
        if _alive(worker):
            os.kill(worker, signal.SIGKILL)
        if parent.poll() is None:
            parent.kill()


@linux_only
def test_the_kernel_ends_a_worker_busy_in_native_code_when_its_parent_is_killed() -> None:
    seconds, pid = _orphan_dies(kernel_watch=True, busy=True)
    assert seconds is not None, f"worker {pid} outlived its SIGKILLed parent"


@linux_only
def test_the_watchdog_ends_an_orphan_without_the_kernel_watch() -> None:
    seconds, pid = _orphan_dies(kernel_watch=False, busy=False)
    assert seconds is not None, f"worker {pid} outlived its SIGKILLed parent"
    assert seconds < PARENT_POLL_S + 2.0


class _SlowSolver(ChunkedIKSolver):
    """Every chunk takes CHUNK_S: an interrupted solve must not wait for it."""

    def solve_range(self, targets: Any, robot: Any, start: int, stop: int) -> Any:
        time.sleep(CHUNK_S)
        raise AssertionError("the chunk was meant to be abandoned")

    def refine(self, targets: Any, robot: Any, frames: np.ndarray, starts: Any) -> Any:
        raise AssertionError("not reached")


def test_an_interrupted_solve_stops_its_workers_at_once() -> None:
    """Ctrl-C while both workers are inside a chunk: the solve raises KeyboardInterrupt
    within seconds (before: ``shutdown(wait=True)`` waited for the chunks, and the queued
    ones after them), and no worker is left."""
    solver = _SlowSolver(workers=2, continuity="none")
    targets, robot = SimpleNamespace(frames=8), SimpleNamespace()
    main = threading.main_thread().ident
    assert main is not None and threading.current_thread().ident == main
    # SIGINT as Ctrl-C even where this process was started with it ignored (a background
    # job of a shell without job control, as CI scripts run).
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    timer = threading.Timer(2.0, signal.pthread_kill, (main, signal.SIGINT))
    timer.start()
    start = time.monotonic()
    try:
        with pytest.raises(KeyboardInterrupt):
            solver.solve(targets, robot)  # type: ignore[arg-type]
        elapsed = time.monotonic() - start
    finally:
        timer.cancel()
        solver.close(at_once=True)
        signal.signal(signal.SIGINT, before)
    assert elapsed < 2.0 + GONE_TIMEOUT_S, f"the interrupted solve took {elapsed:.1f} s"
    assert solver.pool is None
    assert not multiprocessing.active_children(), "a worker outlived the interrupted solve"
