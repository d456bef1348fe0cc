"""The engine (retarget_framework/engine.py) on stand-in stages: its threading policy and
the inputs it refuses before running anything. Its runs of real stages, their outputs and
their faults, are in test_faults.py, test_run_dirs.py and test_determinism.py."""

from __future__ import annotations

import contextlib
from types import SimpleNamespace

import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from retarget_framework.engine import run, run_sequence
from retarget_framework.errors import ConfigError, InputError


def thread_counts() -> set[int]:
    """The thread count of every BLAS and OpenMP pool loaded."""
    return {p["num_threads"] for p in threadpool_info()}


class SeenError(Exception):
    """The first stage has looked: the rest of the run is not needed."""


def pipeline(reconstruct: object) -> SimpleNamespace:
    return SimpleNamespace(
        robot=SimpleNamespace(kinematics=None),
        resample=SimpleNamespace(planned_frames=lambda frames, fps: frames),
        reconstructor=SimpleNamespace(reconstruct=reconstruct),
    )


def observations(frames: int) -> SimpleNamespace:
    return SimpleNamespace(sequence="s", frames=frames, fps=30.0)


CLOCK = SimpleNamespace(stage=lambda name: contextlib.nullcontext())


def test_the_engine_runs_its_stages_single_threaded(tmp_path) -> None:
    """run_sequence enters the policy around every stage (a stage sees one thread)."""
    seen: list[set[int]] = []

    def reconstruct(observations: object) -> None:
        seen.append(thread_counts())
        raise SeenError

    with threadpool_limits(limits=2), pytest.raises(SeenError):
        assert thread_counts() == {2}
        run_sequence(pipeline(reconstruct), observations(1), CLOCK, tmp_path, {})  # type: ignore[arg-type]
    assert seen == [{1}]


def test_a_sequence_without_frames_is_refused_before_any_stage(tmp_path) -> None:
    def reconstruct(observations: object) -> None:
        raise AssertionError("no stage runs on an empty sequence")

    with pytest.raises(InputError, match="sequence 's' holds no frame"):
        run_sequence(pipeline(reconstruct), observations(0), CLOCK, tmp_path, {})  # type: ignore[arg-type]


def test_a_run_of_no_sequence_is_refused_and_claims_no_directory(tmp_path) -> None:
    pipe = SimpleNamespace(observer=SimpleNamespace(sequences=list))
    with pytest.raises(ConfigError, match="the observer selected no sequence"):
        run(pipe, tmp_path / "out", {})  # type: ignore[arg-type]
    assert not (tmp_path / "out").exists()
