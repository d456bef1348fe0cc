"""Two ``retarget`` processes started at once never share a results directory.

Each run claims its directory by creating the ``INCOMPLETE`` marker exclusively, and
writes its own Hydra record (``.hydra/``) there; Hydra's default run directory is named
to the microsecond with the process id. Before, two runs given the same ``output.dir``
(or the same Hydra run directory: the default name of two runs started in the same
second) wrote into one directory: one ``summary.json`` lost the other run's sequence,
the ``.hydra`` record described the other run, and the second run to finish crashed
with a ``FileNotFoundError`` traceback on the marker the first had removed.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from cli_commands import FAST, RETARGET

from retarget_framework.engine import INCOMPLETE_MARKER, run
from retarget_framework.errors import InputError

SEQUENCES = ("person", "work")  # one per process: each result says whose it is
TIMEOUT_S = 600.0  # two runs sharing a loaded machine


def _strict_json(text: str) -> Any:
    """Parse RFC 8259 JSON: a bare NaN or Infinity is an error."""
    return json.loads(text, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))


def _run_two_at_once(cwd: Path, *args: str) -> list[subprocess.CompletedProcess[str]]:
    procs = [
        subprocess.Popen(
            [*RETARGET, *FAST, f"observer.sequence={sequence}", *args],
            cwd=cwd,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for sequence in SEQUENCES
    ]
    done = []
    for proc in procs:
        try:
            stdout, stderr = proc.communicate(timeout=TIMEOUT_S)
        finally:
            if proc.poll() is None:
                proc.kill()
        done.append(subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr))
    return done


def _check_separate_results(
    runs: list[subprocess.CompletedProcess[str]], directories: list[Path]
) -> None:
    """Each run exited 0 and names its own directory, which holds its complete results
    and its own record, and nothing of the other run."""
    assert len(directories) == len(set(directories)) == 2, directories
    for proc, sequence in zip(runs, SEQUENCES, strict=True):
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert "Traceback" not in proc.stderr
        (line,) = [s for s in proc.stdout.splitlines() if s.startswith("results written to ")]
        out = Path(line.removeprefix("results written to "))
        assert out in directories
        summary = _strict_json((out / "summary.json").read_text())
        assert list(summary["sequences"]) == [sequence]
        assert summary["sequences"][sequence]["sequence"] == sequence
        overrides = (out / ".hydra" / "overrides.yaml").read_text()
        assert f"observer.sequence={sequence}" in overrides
        assert sequence in (out / ".hydra" / "config.yaml").read_text()
        assert not (out / INCOMPLETE_MARKER).exists()
        assert sorted(p.name for p in out.iterdir() if p.is_dir() and p.name != ".hydra") == [
            sequence
        ]
        with np.load(out / sequence / "trajectory.npz", allow_pickle=False) as npz:
            assert npz["q"].shape[1] == 26 and np.all(np.isfinite(npz["q"]))


@pytest.mark.slow
def test_two_runs_into_one_output_dir_take_dir_and_dir_1(tmp_path: Path) -> None:
    """The README's contract for a directory that is taken: the run goes to ``<dir>-1``."""
    out = tmp_path / "results"
    runs = _run_two_at_once(tmp_path, f"output.dir={out}")
    _check_separate_results(runs, [out, tmp_path / "results-1"])
    moved = [r for r in runs if "results-1" in r.stdout]
    assert len(moved) == 1
    assert f"{out} already holds results or another run's INCOMPLETE marker" in moved[0].stdout


@pytest.mark.slow
def test_two_runs_given_one_hydra_run_dir_keep_their_own_results_and_record(
    tmp_path: Path,
) -> None:
    """The collision of two default names, forced: both Hydra processes get one run
    directory; the runs still write two complete results with two records."""
    shared = tmp_path / "hydra-run"
    runs = _run_two_at_once(tmp_path, f"hydra.run.dir={shared}")
    _check_separate_results(runs, [shared, tmp_path / "hydra-run-1"])


@pytest.mark.slow
def test_two_runs_started_together_get_two_default_directories(tmp_path: Path) -> None:
    """No ``output.dir``: ``outputs/<date>/<time>.<microseconds>-<pid>`` (the default
    named to the second put two runs started in the same second into one)."""
    runs = _run_two_at_once(tmp_path)
    directories = sorted(p.parent for p in (tmp_path / "outputs").glob("*/*/summary.json"))
    _check_separate_results(runs, directories)
    for directory in directories:
        date, name = directory.relative_to(tmp_path / "outputs").parts
        assert len(date) == len("2026-12-22") and name.count(".") == 1 and name.count("-") == 3


class _MissingInput:
    """An observer whose only sequence fails to load (a user error before any result)."""

    def sequences(self) -> list[str]:
        return ["clip"]

    def observe(self, sequence: str) -> None:
        raise InputError("observer.path='clip.mp4': no such file")


def _failing_pipeline() -> SimpleNamespace:
    return SimpleNamespace(observer=_MissingInput(), solver=SimpleNamespace(close=lambda: None))


RECORD = {".hydra/overrides.yaml": "- observer.path=clip.mp4\n"}


def test_a_run_failing_before_any_sequence_leaves_no_directory_it_made(tmp_path: Path) -> None:
    out = tmp_path / "results"
    with pytest.raises(InputError, match=r"clip\.mp4"):
        run(_failing_pipeline(), out, {}, RECORD)  # type: ignore[arg-type]
    assert not out.exists()  # neither the marker, nor the record, nor the directory


def test_a_run_failing_in_hydras_directory_keeps_its_record_beside_the_log(
    tmp_path: Path,
) -> None:
    """Hydra's run directory (made before the run, holding its log) is not the run's to
    remove: as before, the record and the marker stay and say that nothing finished."""
    hydra_dir = tmp_path / "hydra"
    hydra_dir.mkdir()
    (hydra_dir / "cli.log").write_text("error: observer.path='clip.mp4': no such file\n")
    with pytest.raises(InputError):
        run(_failing_pipeline(), hydra_dir, {}, RECORD)  # type: ignore[arg-type]
    assert (hydra_dir / ".hydra" / "overrides.yaml").read_text() == RECORD[".hydra/overrides.yaml"]
    assert "complete sequences: none" in (hydra_dir / INCOMPLETE_MARKER).read_text()
