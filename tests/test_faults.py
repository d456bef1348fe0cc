"""Faults during a run: a frame the IK cannot solve, a crashing sink, an interrupt, a kill.

- A frame on which every initialization candidate fails holds the reference
  configuration, is flagged (``IKResult.fallback``, not converged) and counted in
  ``ik.fallback_frames``/``ik.unconverged_frames``; the run goes on. (A frame whose
  targets are not finite does the same in every solver:
  ``tests/plugins/solvers/test_solver_contract.py``.)
- A sink that crashes does not lose the trajectory, which the first sink wrote.
- ``KeyboardInterrupt`` (in-process, and SIGINT to a real ``retarget`` process) and
  SIGKILL leave the sequences finished before intact, no ``summary.json``, the
  ``INCOMPLETE`` marker, and no visible partial file.
- A run with an IK worker pool stopped by Ctrl-C (SIGINT to its process group), SIGTERM or
  SIGKILL leaves no worker behind; Ctrl-C and SIGTERM end it with one line on stderr, no
  traceback, the signal's own exit status, and the marker naming the finished sequences
  (which it names after SIGKILL too: it is rewritten after every sequence).
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_commands import FAST, RETARGET, default_sigint

from retarget_framework.engine import INCOMPLETE_MARKER, run
from retarget_framework.errors import RetargetError
from retarget_framework.stages import Sink

FIRST_RESULT_TIMEOUT_S = 240.0  # a loaded CI machine: start-up plus one demo sequence
POLL_S = 0.05
WORKERS_GONE_TIMEOUT_S = 5.0  # [s] after the parent has ended
RUN_ID_VARIABLE = "RETARGET_TEST_RUN_ID"  # marks a run's processes, its forked workers too


def _pipeline(*overrides: str) -> tuple[Any, dict[str, Any]]:
    from hydra import compose, initialize_config_module

    from retarget_framework import progress
    from retarget_framework.api import build_pipeline
    from retarget_framework.plugins import register_configs

    register_configs()
    progress.set_enabled(False)
    with initialize_config_module(config_module="retarget_conf", version_base="1.3"):
        cfg = compose("config", overrides=[*FAST, *overrides])
    return build_pipeline(cfg)


def test_every_candidate_failing_does_not_abort_the_run(tmp_path: Path) -> None:
    """A solver whose every candidate leaves the joint limits on every frame: the run
    finishes, each frame holds the reference, and the metrics and report say so."""
    from retarget_plugins.solvers.pinocchio_solver import PinocchioSolver

    class _Diverging(PinocchioSolver):
        def run_stage(self, objective, q, ft, stage):  # type: ignore[no-untyped-def]
            return q + 100.0, False  # far outside every limit

    pipe, run_settings = _pipeline("observer.sequence=person")
    pipe = dataclasses.replace(pipe, solver=_Diverging(candidates=2, library_size=64))
    summary = run(pipe, tmp_path / "run", run_settings)
    metrics = summary["sequences"]["person"]
    T = metrics["frames"]
    assert metrics["ik.fallback_frames"] == T and metrics["ik.unconverged_frames"] == T
    assert metrics["validation.joint_limit_violations"] == 0
    report = (tmp_path / "run" / "person" / "report.md").read_text()
    assert f"IK found no valid configuration on {T} frame(s) (frames 0-{T - 1})" in report
    with np.load(tmp_path / "run" / "person" / "trajectory.npz", allow_pickle=False) as npz:
        assert np.all(np.isfinite(npz["q"]))


class _Crash(Sink):
    def __init__(self, error: BaseException) -> None:
        self.error = error

    def write(self, result: Any, context: Any) -> list[Path]:
        raise self.error


def test_a_crashing_sink_keeps_the_trajectory(tmp_path: Path) -> None:
    pipe, run_settings = _pipeline("observer.sequence=person")
    sinks = {"trajectory": pipe.sinks["trajectory"], "boom": _Crash(RuntimeError("disk on fire"))}
    pipe = dataclasses.replace(pipe, sinks=sinks)
    out = tmp_path / "run"
    with pytest.raises(
        RetargetError, match=r"sink 'boom' failed on sequence 'person': disk on fire"
    ):
        run(pipe, out, run_settings)
    with np.load(out / "person" / "trajectory.npz", allow_pickle=False) as npz:
        assert np.all(np.isfinite(npz["q"])) and npz["q"].shape[1] == 26
    assert not (out / "summary.json").exists()
    assert "complete sequences: none" in (out / INCOMPLETE_MARKER).read_text()


def test_keyboard_interrupt_while_writing_leaves_no_partial_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Ctrl-C inside the trajectory writer, on the second sequence: the first sequence's
    files are intact, the second has no trajectory and no temporary file."""
    pipe, run_settings = _pipeline("observer.sequence=all")
    names = pipe.observer.sequences()[:2]
    observer = pipe.observer
    pipe = dataclasses.replace(pipe, observer=_Only(observer, names))
    from retarget_framework import io as io_module

    real = io_module.npz_bytes
    calls = {"n": 0}

    def interrupted(arrays: dict[str, np.ndarray]) -> bytes:
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(arrays)

    monkeypatch.setattr(io_module, "npz_bytes", interrupted)
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        run(pipe, out, run_settings)
    first, second = out / names[0], out / names[1]
    with np.load(first / "trajectory.npz", allow_pickle=False) as npz:
        assert np.all(np.isfinite(npz["q"]))
    json.loads((first / "metrics.json").read_text())
    assert not (second / "trajectory.npz").exists()
    assert not list(out.rglob("*.tmp"))
    assert not (out / "summary.json").exists()
    assert f"complete sequences: {names[0]}" in (out / INCOMPLETE_MARKER).read_text()


class _Only:
    """The wrapped observer, restricted to ``names``."""

    def __init__(self, observer: Any, names: list[str]) -> None:
        self.observer, self.names = observer, names

    def sequences(self) -> list[str]:
        return list(self.names)

    def observe(self, name: str) -> Any:
        return self.observer.observe(name)


def _start(out: Path) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [*RETARGET, *FAST, "observer.sequence=all", f"output.dir={out}"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=env,
        preexec_fn=default_sigint,
    )


def _wait_for_first_sequence(proc: subprocess.Popen[bytes], out: Path) -> None:
    deadline = time.monotonic() + FIRST_RESULT_TIMEOUT_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(
                f"the run ended early: {proc.stderr.read().decode() if proc.stderr else ''}"
            )
        if any(out.glob("*/report.md")):
            return
        time.sleep(POLL_S)
    proc.kill()
    pytest.fail("no sequence finished in time")


def _check_interrupted(out: Path) -> list[str]:
    """Earlier results intact; nothing that parses as a complete run; marker present."""
    assert not (out / "summary.json").exists()
    assert (out / INCOMPLETE_MARKER).is_file()
    done = []
    for seq in sorted(p for p in out.iterdir() if p.is_dir()):
        if (seq / "report.md").exists():  # the last sink: the sequence is complete
            with np.load(seq / "trajectory.npz", allow_pickle=False) as npz:
                assert np.all(np.isfinite(npz["q"])) and npz["q"].shape[1] == 26
            metrics = json.loads((seq / "metrics.json").read_text())
            assert metrics["sequence"] == seq.name
            done.append(seq.name)
        for name in ("trajectory.npz", "metrics.json"):
            if (seq / name).exists():  # whatever exists is complete (atomic renames)
                if name.endswith(".npz"):
                    with np.load(seq / name, allow_pickle=False) as npz:
                        assert npz["q"].ndim == 2
                else:
                    json.loads((seq / name).read_text())
    assert done, "the sequence finished before the signal must survive it"
    return done


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
def test_a_killed_run_keeps_earlier_results(tmp_path: Path, sig: signal.Signals) -> None:
    out = tmp_path / "run"
    proc = _start(out)
    try:
        _wait_for_first_sequence(proc, out)
        proc.send_signal(sig)
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0
    done = _check_interrupted(out)
    if sig == signal.SIGINT:
        # Python unwinds: temporary files are removed and the marker names what finished.
        assert not list(out.rglob("*.tmp"))
        marker = (out / INCOMPLETE_MARKER).read_text()
        assert "stopped before it finished" in marker
        assert all(name in marker for name in done)


def test_a_hand_never_seen_holds_its_preset_and_the_arms_are_retargeted(tmp_path: Path) -> None:
    """The right hand is missing from every frame: the arms still follow the person, the
    right hand's six channels hold one preset throughout, and the report says which."""
    pipe, run_settings = _pipeline("observer.sequence=person")
    obs = pipe.observer.observe("person")
    hidden: dict[str, Any] = {}
    for name in ("hand_2d", "hand_2d_conf", "hand_local_3d", "hand_local_conf", "init_hand_3d"):
        value = getattr(obs, name).copy()
        value[:, 1] = 0.0 if name.endswith("conf") else np.nan
        hidden[name] = value
    obs = dataclasses.replace(obs, truth=None, **hidden)
    pipe = dataclasses.replace(pipe, observer=_Only(_Fixed(obs), ["person"]))
    metrics = run(pipe, tmp_path / "run", run_settings)["sequences"]["person"]
    robot = pipe.robot.kinematics
    with np.load(tmp_path / "run" / "person" / "trajectory.npz", allow_pickle=False) as npz:
        q = npz["q"]
    right_hand = q[:, robot.hand_slice(1)]
    assert np.all(right_hand == right_hand[0])  # one preset, held
    arms = q[:, : robot.arm_dof]
    assert np.ptp(arms, axis=0).max() > 0.3  # [rad] the arms move with the sign
    assert metrics["retarget.upper_arm_deg_mean"] < 20.0
    report = (tmp_path / "run" / "person" / "report.md").read_text()
    assert "the right hand is never seen: held at the" in report
    assert f"preset in every frame (0-{q.shape[0] - 1})" in report


class _Fixed:
    def __init__(self, observations: Any) -> None:
        self.observations = observations

    def observe(self, name: str) -> Any:
        return self.observations


def _processes_of_run(run_id: str) -> set[int]:
    """Live processes whose environment carries ``run_id``: a run and its forked workers,
    found even after they were reparented (a zombie's environment reads empty)."""
    mark = f"{RUN_ID_VARIABLE}={run_id}".encode()
    found = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            environ = (entry / "environ").read_bytes()
        except OSError:  # gone, or not ours to read
            continue
        if mark in environ.split(b"\0"):
            found.add(int(entry.name))
    return found


def _start_with_workers(out: Path, run_id: str, stderr: Any) -> subprocess.Popen[bytes]:
    """``retarget`` on every demo sequence with a pool of two IK workers, in its own
    session (so that a signal to its process group reaches it and its workers only)."""
    fast = [o for o in FAST if not o.startswith("solver.workers=")]
    return subprocess.Popen(
        [*RETARGET, *fast, "solver.workers=2", "observer.sequence=all", f"output.dir={out}"],
        stdout=subprocess.DEVNULL,
        stderr=stderr,
        env={**os.environ, "PYTHONUNBUFFERED": "1", RUN_ID_VARIABLE: run_id},
        start_new_session=True,
        preexec_fn=default_sigint,
    )


def _wait_for_workers(proc: subprocess.Popen[bytes], run_id: str) -> set[int]:
    """The run's workers, once the pool exists (it is kept for the next sequences)."""
    deadline = time.monotonic() + FIRST_RESULT_TIMEOUT_S
    while time.monotonic() < deadline and proc.poll() is None:
        workers = _processes_of_run(run_id) - {proc.pid}
        if len(workers) >= 2:
            return workers
        time.sleep(POLL_S)
    pytest.fail(f"the run never had its two workers (exit status {proc.poll()})")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize(
    ("sig", "to_group"),
    [(signal.SIGINT, True), (signal.SIGTERM, False), (signal.SIGKILL, False)],
    ids=["Ctrl-C", "SIGTERM", "SIGKILL"],
)
def test_a_stopped_run_leaves_no_worker_and_names_what_finished(
    tmp_path: Path, sig: signal.Signals, to_group: bool
) -> None:
    """Before: after SIGTERM or SIGKILL both workers (~280 MB each) were alive minutes
    later, reparented to PID 1; after SIGTERM the marker named no sequence; Ctrl-C
    printed a 56-line KeyboardInterrupt traceback."""
    out, run_id = tmp_path / "run", uuid.uuid4().hex
    with open(tmp_path / "stderr.txt", "w+b") as stderr:
        proc = _start_with_workers(out, run_id, stderr)
        try:
            _wait_for_first_sequence(proc, out)
            workers = _wait_for_workers(proc, run_id)
            if to_group:
                os.killpg(proc.pid, sig)  # what a terminal's Ctrl-C does
            else:
                proc.send_signal(sig)
            proc.wait(timeout=120)
            deadline = time.monotonic() + WORKERS_GONE_TIMEOUT_S
            while _processes_of_run(run_id) and time.monotonic() < deadline:
                time.sleep(POLL_S)
            left = _processes_of_run(run_id)
        finally:
            for pid in _processes_of_run(run_id):
                os.kill(pid, signal.SIGKILL)
            if proc.poll() is None:
                proc.kill()
        stderr.seek(0)
        errors = stderr.read().decode()
    assert not left, f"processes {sorted(left)} (workers: {sorted(workers)}) outlived the run"
    assert proc.returncode == -sig, errors  # ended by the signal: a shell shows 128 + sig
    if sig != signal.SIGKILL:
        assert "Traceback" not in errors
        assert len(errors.splitlines()) == 1, errors
    done = _check_interrupted(out)
    marker = (out / INCOMPLETE_MARKER).read_text()
    assert all(name in marker for name in done), marker
    if sig == signal.SIGKILL:
        assert "complete sequences so far: " in marker
        return
    assert f"stopped before it finished (interrupted by {sig.name})" in marker
    assert errors.strip() == (
        f"retarget: stopped by {sig.name}; {len(done)} complete sequence(s) kept in {out} "
        f"(listed in its {INCOMPLETE_MARKER} marker)"
    )
