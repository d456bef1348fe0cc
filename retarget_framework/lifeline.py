"""Forked worker processes end with the process that forked them, however it ends.

A pool worker waits on its task queue. When its parent dies without shutting the pool
down (SIGKILL, the OOM killer, a crash in native code, a signal whose default action
ends the process) nothing ever wakes it: the workers hold the queue's write end
themselves, so no end-of-file arrives. Before this module, a ``retarget`` run with
``solver.workers=2`` killed after its first sequence left both workers alive minutes
later, reparented to PID 1, holding their memory and the run's stdout and stderr, so a
caller waiting for those pipes to close hung as well.

A :class:`Lifeline` is made in the parent before the pool forks and attached in each
worker (the pool's initializer). Two watches, because neither covers every case:

- Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)``. The kernel kills the worker the moment the
  parent dies, even while the worker is busy in native code holding the GIL. The kernel
  ties it to the *thread* that forked, not the process, so it is armed only when the
  main thread forked: a pool forked from another thread would lose its workers when
  that thread ended, with the process still alive.
- Everywhere: a watchdog thread in the worker ends it when ``os.getppid()`` is no longer
  the parent (the orphan was reparented), checked every :data:`PARENT_POLL_S`; and at
  once when the parent sets :attr:`Lifeline.stop`, which an interrupted parent does so
  that it need not wait for the chunks in progress (up to two per worker) to finish.

Workers ignore SIGINT: Ctrl-C reaches the whole foreground process group, and a worker
that raised ``KeyboardInterrupt`` would print its own traceback. The parent decides, and
stops them through :attr:`Lifeline.stop`. SIGTERM gets its default action back, since a
worker inherits the parent's Python handler (:mod:`retarget_framework.interrupts`)
through the fork, and ``ProcessPoolExecutor`` terminates the workers of a broken pool
with SIGTERM.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
from dataclasses import dataclass
from multiprocessing.context import BaseContext
from multiprocessing.synchronize import Event

PARENT_POLL_S = 0.25  # [s] how often a worker checks that its parent is alive
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
ORPHANED_EXIT = 3  # a worker's exit status when it ends because its parent went away


@dataclass(frozen=True)
class Lifeline:
    """What a forked worker needs to end with its parent.

    Attributes:
        parent_pid: the process that forks the pool.
        stop: set by the parent to end every worker at once.
        kernel_watch: arm ``PR_SET_PDEATHSIG`` (the main thread forks the pool).
    """

    parent_pid: int
    stop: Event
    kernel_watch: bool

    @classmethod
    def for_pool(cls, context: BaseContext) -> Lifeline:
        """Made in the thread that starts the pool's workers (before they fork)."""
        return cls(
            parent_pid=os.getpid(),
            stop=context.Event(),
            kernel_watch=threading.current_thread() is threading.main_thread(),
        )

    def attach(self) -> None:
        """In the worker, first thing: install both watches and the signal dispositions."""
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        if self.kernel_watch:
            _die_with_parent_thread()
        if os.getppid() != self.parent_pid:  # the parent died before the watch was armed
            os._exit(ORPHANED_EXIT)
        threading.Thread(target=self._watch, name="parent-watch", daemon=True).start()

    def _watch(self) -> None:
        while not self.stop.wait(PARENT_POLL_S):
            if os.getppid() != self.parent_pid:
                break
        os._exit(ORPHANED_EXIT)  # no cleanup: the parent that would take the results is gone


def _die_with_parent_thread() -> bool:
    """Ask the Linux kernel to SIGKILL this process when the thread that forked it ends;
    True if armed. Elsewhere, or if the call fails, the watchdog thread alone covers it
    (a worker is not refused for want of the faster watch)."""
    if not sys.platform.startswith("linux"):
        return False
    libc = ctypes.CDLL(None, use_errno=True)
    return bool(libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0)
