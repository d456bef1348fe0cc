"""Two ``retarget`` runs with the same seed and inputs write byte-identical trajectories.

Runs the real command line twice (in parallel, two processes) with the default
reconstruction (the unified optimisation, torch), repair and hand adapter, and compares
every sequence's ``trajectory.npz`` byte for byte: fixed seeds everywhere, no time stamps
in the archive, results independent of worker scheduling.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

RETARGET = [sys.executable, "-c", "from retarget_framework.cli import main; main()"]
RUN_TIMEOUT_S = 900
ARGS = [
    "+robot=haier_s01",
    "+solver=batched",
    "solver.candidates=2",
    "observer.sequence=grasp_right_mid",
    "seed=3",
    "progress=false",
    "~sinks.plots",
    "~sinks.rerun",
    "~sinks.video",
]


def test_two_runs_write_byte_identical_trajectories(tmp_path: Path) -> None:
    runs = [tmp_path / "a", tmp_path / "b"]
    procs = [
        subprocess.Popen(
            [*RETARGET, *ARGS, f"output.dir={out}"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for out in runs
    ]
    for proc in procs:
        _, err = proc.communicate(timeout=RUN_TIMEOUT_S)
        assert proc.returncode == 0, err
    first, second = (sorted(out.glob("*/trajectory.npz")) for out in runs)
    assert [p.parent.name for p in first] == ["grasp_right_mid"]
    assert [p.relative_to(runs[0]) for p in first] == [p.relative_to(runs[1]) for p in second]
    for a, b in zip(first, second, strict=True):
        assert a.read_bytes() == b.read_bytes(), f"{a.parent.name}: trajectories differ"
        # The CSV is derived from the same numbers; it must agree too.
        assert (a.parent / "trajectory.csv").read_bytes() == (
            b.parent / "trajectory.csv"
        ).read_bytes()
