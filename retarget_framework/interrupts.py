"""Stopping the command line: SIGTERM is handled like Ctrl-C, and neither prints a traceback.

Ctrl-C raises ``KeyboardInterrupt`` in the main thread, and everything that must happen
when a run stops early is written for it: the engine names the finished sequences in the
``INCOMPLETE`` marker, the IK solver stops its worker pool, Hydra restores its state.
SIGTERM (``kill``, a scheduler's time limit, ``docker stop``, systemd) ended the process
at once instead, leaving a marker that named nothing. :func:`stops_quietly` raises
:class:`Terminated`, a ``KeyboardInterrupt``, for it, so both take the same path.

Either way the command ends with one line on stderr (what stopped it, and where the
finished sequences are) and the way Python ends an interrupted program: by the signal
itself (Python does this for an uncaught ``KeyboardInterrupt`` since 3.8), so a shell
reports 130 after SIGINT and 143 after SIGTERM, and a calling script can tell that its
child was interrupted rather than failed (``bash`` stops a loop on a child killed by
SIGINT). The library itself installs no handler: a program that embeds the engine keeps
its own signal policy.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable
from types import FrameType
from typing import NoReturn, ParamSpec, TypeVar

P = ParamSpec("P")
R = TypeVar("R")


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived. A ``KeyboardInterrupt``, so every cleanup written for Ctrl-C (the
    engine's marker, the solver's pool, ``ProcessPoolExecutor`` and Hydra) runs for it."""


def signal_of(interrupt: KeyboardInterrupt) -> signal.Signals:
    """The signal behind an interrupt: SIGTERM for :class:`Terminated`, else SIGINT."""
    return signal.SIGTERM if isinstance(interrupt, Terminated) else signal.SIGINT


def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    raise Terminated


def stops_quietly(prog: str) -> Callable[[Callable[P, R]], Callable[P, R]]:
    """Wrap the console-script entry point ``prog``: SIGTERM raises :class:`Terminated`
    while it runs, and an interrupt ends it with one line and the signal's own status."""

    def decorate(entry_point: Callable[P, R]) -> Callable[P, R]:
        @functools.wraps(entry_point)
        def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
            if threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGTERM, _raise_terminated)
            try:
                return entry_point(*args, **kwargs)
            except KeyboardInterrupt as interrupt:
                _end_by(prog, interrupt)

        return wrapper

    return decorate


def _end_by(prog: str, interrupt: KeyboardInterrupt) -> NoReturn:
    """Say what stopped ``prog`` (with the notes the run attached: where its results
    are), then end the process by that signal, after flushing what it wrote."""
    signum = signal_of(interrupt)
    notes = getattr(interrupt, "__notes__", [])
    line = f"{prog}: stopped by {signum.name}" + "".join(f"; {note}" for note in notes)
    # A terminal that went away with the interrupt has nobody left to tell.
    with contextlib.suppress(OSError):
        print(line, file=sys.stderr, flush=True)
        sys.stdout.flush()
    logging.shutdown()
    if sys.platform != "win32":
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)
    sys.exit(128 + signum)  # Windows, where a signal cannot end the process the same way
