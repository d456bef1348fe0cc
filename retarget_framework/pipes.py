"""Entry points that write to standard output end quietly when their reader goes away.

``retarget-plugins | head -1`` or ``... | grep -q g1`` closes the pipe as soon as the
reader has what it wants; the next write (or the interpreter's final flush) then raises
``BrokenPipeError``. Python's own advice (the ``signal`` module's note on SIGPIPE) is what
this does: catch it, point the stdout descriptor at ``/dev/null`` so the final flush cannot
raise again, and exit 0 -- the reader closing early is a success, not a failure. Restoring
the default SIGPIPE action instead would exit 141, which fails under ``set -o pipefail``.
"""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable
from typing import ParamSpec, TypeVar

P = ParamSpec("P")
R = TypeVar("R")


def _flush_or_detach() -> bool:
    """Flush stdout; if its reader has gone, send what is buffered to /dev/null instead.

    Returns False when the reader had gone.
    """
    try:
        sys.stdout.flush()
        return True
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, sys.stdout.fileno())
        finally:
            os.close(devnull)
        return False


def quiet_on_closed_stdout(entry_point: Callable[P, R]) -> Callable[P, R]:
    """Wrap a console-script entry point: a closed stdout ends it with exit status 0.

    The wrapper flushes stdout before returning, so a pipe closed after the last ``print``
    is caught here and not in the interpreter's shutdown, where it would print "Exception
    ignored" and exit 120. An entry point that exits with a status of its own (``sys.exit``)
    keeps that status: only the write that found the pipe closed is forgiven.
    """

    @functools.wraps(entry_point)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            result = entry_point(*args, **kwargs)
        except BrokenPipeError:
            _flush_or_detach()
            sys.exit(0)
        except SystemExit:
            _flush_or_detach()
            raise
        if not _flush_or_detach():
            sys.exit(0)
        return result

    return wrapper
