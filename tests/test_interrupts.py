"""Stopping the command line (retarget_framework/interrupts.py): SIGTERM is taken like
Ctrl-C, and either ends the process with one line and the signal's own status."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest

from retarget_framework.interrupts import Terminated, signal_of, stops_quietly


def test_terminated_is_an_interrupt_so_ctrl_c_cleanups_run_for_it() -> None:
    assert issubclass(Terminated, KeyboardInterrupt)
    assert signal_of(Terminated()) is signal.SIGTERM
    assert signal_of(KeyboardInterrupt()) is signal.SIGINT


def test_a_wrapped_entry_point_returns_its_value_and_restores_nothing_else() -> None:
    @stops_quietly("prog")
    def entry(x: int) -> int:
        return x + 1

    before = signal.getsignal(signal.SIGTERM)
    try:
        assert entry(1) == 2
        assert entry.__name__ == "entry"
    finally:
        signal.signal(signal.SIGTERM, before)


PROGRAM = """
import os, signal
from retarget_framework.interrupts import stops_quietly

@stops_quietly("prog")
def main():
    {body}

main()
"""


def _run(body: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", PROGRAM.format(body=body)],
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.skipif(sys.platform == "win32", reason="ends by the signal itself on POSIX")
@pytest.mark.parametrize(
    ("body", "signum"),
    [
        ("os.kill(os.getpid(), signal.SIGTERM); signal.pause()", signal.SIGTERM),
        ("raise KeyboardInterrupt", signal.SIGINT),
    ],
    ids=["SIGTERM", "Ctrl-C"],
)
def test_an_interrupt_ends_with_one_line_and_the_signals_status(
    body: str, signum: signal.Signals
) -> None:
    done = _run(body)
    assert done.returncode == -signum, done.stderr
    assert done.stderr == f"prog: stopped by {signum.name}\n"
    assert "Traceback" not in done.stderr


@pytest.mark.skipif(sys.platform == "win32", reason="ends by the signal itself on POSIX")
def test_the_notes_a_run_attached_follow_the_line() -> None:
    done = _run("e = KeyboardInterrupt(); e.add_note('2 sequence(s) kept in out'); raise e")
    assert done.stderr == "prog: stopped by SIGINT; 2 sequence(s) kept in out\n"
