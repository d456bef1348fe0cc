"""Native libraries' console chatter, filtered at the file-descriptor level.

Some libraries log from C++ straight to file descriptor 2, past Python's ``logging``
(MediaPipe: ``W0000 00:00:... inference_feedback_manager.cc:114] Feedback manager requires
a model with a single signature inference``, TensorFlow Lite's ``INFO: Created TensorFlow
Lite XNNPACK delegate for CPU``, absl's ``WARNING: All log messages before
absl::InitializeLog() is called are written to STDERR``), a dozen lines a run that say
nothing to a user. :func:`filtered_stderr` routes fd 2 through a pipe for the duration of a
block and drops the lines a predicate names; everything else (progress bars, the
product's own log lines, any real error) is forwarded as it comes. ``verbose=true`` turns
the filter off (:func:`set_quiet`).
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
from collections.abc import Callable, Iterator

_quiet = True


def set_quiet(quiet: bool) -> None:
    """Whether :func:`filtered_stderr` filters (the CLI's ``verbose`` option)."""
    global _quiet
    _quiet = quiet


@contextlib.contextmanager
def filtered_stderr(drop: Callable[[str], bool]) -> Iterator[None]:
    """Within the block, lines written to fd 2 for which ``drop(line)`` is true are not
    shown. Partial lines (a progress bar's ``\\r`` updates) are forwarded at once."""
    if not _quiet:
        yield
        return
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no usable fd 2 (closed, or not a real descriptor)
        yield
        return
    read_end, write_end = os.pipe()
    os.dup2(write_end, 2)
    os.close(write_end)
    forwarder = threading.Thread(target=_forward, args=(read_end, saved, drop), daemon=True)
    forwarder.start()
    try:
        yield
    finally:
        with contextlib.suppress(ValueError, OSError):
            sys.stderr.flush()
        os.dup2(saved, 2)  # closes the pipe's last write end: the forwarder sees EOF
        forwarder.join()
        os.close(read_end)
        os.close(saved)


def _forward(read_end: int, out: int, drop: Callable[[str], bool]) -> None:
    pending = b""
    while chunk := os.read(read_end, 65536):
        pending += chunk
        # Complete lines are judged whole; a segment ended by '\r' (a progress bar
        # redrawing itself) goes out as it is.
        while True:
            cut = min((i for i in (pending.find(b"\n"), pending.find(b"\r")) if i >= 0), default=-1)
            if cut < 0:
                break
            segment, pending = pending[: cut + 1], pending[cut + 1 :]
            if not drop(segment.decode("utf-8", "replace").strip("\r\n")):
                _write(out, segment)
    if pending and not drop(pending.decode("utf-8", "replace")):
        _write(out, pending)


def _write(fd: int, data: bytes) -> None:
    with contextlib.suppress(OSError):
        while data:
            data = data[os.write(fd, data) :]
