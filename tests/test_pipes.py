"""Entry points whose reader closes stdout early exit 0 without a traceback."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
# How often each reader is tried: the failure depends on timing (the issue saw 2 in 6 with
# unbuffered output), so one run proves little.
REPEATS = 8


def _pipeline(command: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}"}
    return subprocess.run(
        ["bash", "-c", f"set -o pipefail; {command}"],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )


@pytest.mark.parametrize(
    "command",
    [
        "retarget-plugins | head -1",
        "retarget-plugins | grep -q group",
    ],
)
def test_plugins_listing_into_an_early_closing_reader(command: str) -> None:
    with ThreadPoolExecutor(max_workers=2) as pool:
        runs = list(pool.map(lambda _: _pipeline(command), range(REPEATS)))
    for out in runs:
        assert out.returncode == 0, out.stderr
        assert "Traceback" not in out.stderr and "Exception ignored" not in out.stderr


def _child(tmp_path: Path, then_exit: int | None = None) -> Path:
    """A script that writes a line, waits until ``head -1`` has read it and closed the pipe,
    writes more (which only the final flush sends), then returns or exits with a status."""
    body = "print('0', flush=True); time.sleep(0.5); print('1\\n' * 100)"
    if then_exit is not None:
        body += f"; sys.exit({then_exit})"
    script = tmp_path / "child.py"
    script.write_text(
        "import sys, time\n"
        "from retarget_framework.pipes import quiet_on_closed_stdout\n"
        f"@quiet_on_closed_stdout\ndef main():\n    {body}\n"
        "main()\n"
    )
    return script


@pytest.mark.parametrize("unbuffered", ["1", ""])
def test_closed_stdout_after_the_last_write_exits_zero(unbuffered: str, tmp_path: Path) -> None:
    # Buffered, the last write goes into the buffer and the closed pipe is found only by the
    # final flush -- the case the interpreter's shutdown would report with exit 120.
    script = _child(tmp_path)
    out = subprocess.run(
        ["bash", "-c", f"set -o pipefail; {sys.executable} {script} | head -1"],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": unbuffered},
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout == "0\n"
    assert out.stderr == ""


def test_an_entry_points_own_exit_status_is_kept(tmp_path: Path) -> None:
    # Buffered output: the second write waits in the buffer, and the flush that finds the
    # pipe closed happens while ``sys.exit(3)`` is on its way out.
    script = _child(tmp_path, then_exit=3)
    out = subprocess.run(
        ["bash", "-c", f"{sys.executable} {script} | head -1; echo ${{PIPESTATUS[0]}}"],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": ""},
        timeout=120,
    )
    assert out.stdout.splitlines() == ["0", "3"], out.stderr
    assert out.stderr == ""


def test_ci_scripts_have_no_early_exiting_reader_under_pipefail() -> None:
    early_reader = re.compile(r"\|\s*(grep\s+-\w*q|head\b)")
    for script in sorted((ROOT / ".ci").iterdir()):
        text = script.read_text()
        if "pipefail" not in text:
            continue
        code = [line.split("#", 1)[0] for line in text.splitlines()]
        offending = [line for line in code if early_reader.search(line)]
        assert not offending, f"{script.name}: {offending}"
