"""The console scripts as subprocess argument lists (this interpreter, so the tested code is
the installed one), and the quickest valid settings of a real run, for the CLI-level tests."""

from __future__ import annotations

import subprocess
import sys

RETARGET = [sys.executable, "-c", "from retarget_framework.cli import main; main()"]
PLUGINS = [sys.executable, "-c", "from retarget_framework.cli import plugins_main; plugins_main()"]
REPORT = [sys.executable, "-c", "from retarget_framework.report import main; main()"]


def run_command(*args: str) -> subprocess.CompletedProcess[str]:
    """Run a command, its output captured as text (15 minutes at most)."""
    return subprocess.run([*args], capture_output=True, text=True, timeout=900)


# Stages at their cheapest: few IK starts, no optimisation upstream, no slow sinks.
QUICK_STAGES = [
    "solver.candidates=2",
    "solver.library_size=256",
    "reconstruction=framewise",
    "repair=none",
    "progress=false",
    "~sinks.plots",
    "~sinks.rerun",
    "~sinks.video",
    "~sinks.frame_errors",
]
# A whole quick run on the S01 in one process.
FAST = ["+robot=haier_s01", "+solver=batched", "solver.workers=1", *QUICK_STAGES]


def default_sigint() -> None:
    """``preexec_fn`` of a child that must take SIGINT as Ctrl-C. A shell without job control
    starts background commands (CI scripts run with ``&``) with SIGINT ignored, the child
    inherits that, and Python installs no KeyboardInterrupt handler for an ignored signal."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)
