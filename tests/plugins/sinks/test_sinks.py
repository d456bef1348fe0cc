"""Trajectory, metrics and report sinks: files the user and tests rely on."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from retarget_framework.io import loads_json
from retarget_framework.stages.sink import RunContext, SequenceResult
from retarget_framework.types import (
    GeometricTargets,
    HandCommands,
    HumanMotion,
    IKResult,
    Observations,
    RobotTrajectory,
)
from retarget_plugins.sinks.files import (
    MetricsSink,
    ReportSink,
    TrajectorySink,
    default_sinks,
)

NAMES = ("l_shoulder_pitch", "r_shoulder_pitch", "l_thumb", "r_thumb")
T = 6


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


def _trajectory(q: np.ndarray, hand_states: Any = None) -> RobotTrajectory:
    return RobotTrajectory(
        sequence="hello",
        q=q,
        names=NAMES,
        fps=30.0,
        t=np.arange(q.shape[0]) / 30.0,
        residual=np.linspace(0, 1e-3, q.shape[0]),
        hand_states=hand_states,
    )


def _result(
    q: np.ndarray,
    *,
    metrics: dict[str, Any] | None = None,
    hand_states: Any = None,
    nan_reasons: dict[str, str] | None = None,
    converged: np.ndarray | None = None,
) -> SequenceResult:
    frames = q.shape[0]
    obs = Observations(
        sequence="hello",
        fps=30.0,
        image_size=(64, 48),
        intrinsics=np.eye(3),
        valid=np.ones(frames, dtype=bool),
        sources=("demo",),
        notes=("hand 2D missing on frame 3",),
    )
    zeros = np.zeros((frames, 2, 3))
    motion = HumanMotion(
        sequence="hello",
        fps=30.0,
        shoulders=zeros,
        elbows=zeros,
        wrists=zeros,
        hands=np.zeros((frames, 2, 21, 3)),
        valid=np.ones(frames, dtype=bool),
        hand_valid=np.ones((frames, 2), dtype=bool),
        notes=("bridged 2 frames",),
    )
    targets = GeometricTargets(
        sequence="hello",
        fps=30.0,
        active=np.ones((frames, 2), dtype=bool),
        palm_rotation_robot=np.tile(np.eye(3), (frames, 2, 1, 1)),
        notes=("left elbow direction unobservable on 1 frame",),
    )
    ik = IKResult(
        q_arms=q[:, :2],
        residual=np.zeros(frames),
        converged=np.ones(frames, dtype=bool) if converged is None else converged,
    )
    hands = HandCommands(channels=np.zeros((frames, 2, 1)), notes=("'four' -> 'open'",))
    traj = _trajectory(q, hand_states)
    robot = SimpleNamespace(
        command_names=NAMES,
        lower=-np.ones(4),
        upper=np.ones(4),
        description=SimpleNamespace(name="toybot"),
    )
    return SequenceResult(
        observations=obs,
        motion=motion,
        targets=targets,
        ik=ik,
        hands=hands,
        trajectory_before_filter=traj,
        trajectory=traj,
        robot=robot,  # type: ignore[arg-type]
        metrics=metrics if metrics is not None else {"frames": frames, "sequence": "hello"},
        warnings=["something the engine noticed"],
        nan_reasons=nan_reasons or {},
    )


def _context(tmp_path: Path) -> RunContext:
    return RunContext(
        sequence_dir=tmp_path / "hello",
        stages={"filter": "GaussianFilter(sigma_frames=1.25, truncate=3.0, mode='nearest')"},
        settings={
            "filter": {"_target_": "x.GaussianFilter", "sigma_frames": 1.25},
            "seed": 0,
        },
    )


def test_npz_keys_dtypes_and_no_pickle(tmp_path: Path, rng: np.random.Generator) -> None:
    q = rng.uniform(-1, 1, size=(T, 4))
    states = (("open",) * T, ("fist",) * (T - 1) + ("grasp",))
    paths = TrajectorySink().write(_result(q, hand_states=states), _context(tmp_path))
    assert [p.name for p in paths] == ["trajectory.npz", "trajectory.csv"]
    with np.load(paths[0], allow_pickle=False) as data:
        assert set(data.files) == {"q", "names", "fps", "t", "residual", "hand_states"}
        assert all(not data[k].dtype.hasobject for k in data.files)
        assert data["q"].dtype == np.float64
        np.testing.assert_array_equal(data["q"], q)
        assert data["names"].dtype.kind == "U" and tuple(data["names"]) == NAMES
        assert float(data["fps"]) == 30.0
        np.testing.assert_allclose(data["t"], np.arange(T) / 30.0)
        assert data["hand_states"].dtype.kind == "U" and data["hand_states"].shape == (2, T)
        assert data["hand_states"][1, -1] == "grasp"


def test_npz_without_hand_states(tmp_path: Path) -> None:
    paths = TrajectorySink().write(_result(np.zeros((T, 4))), _context(tmp_path))
    with np.load(paths[0], allow_pickle=False) as data:
        assert "hand_states" not in data.files


def test_csv_round_trips_the_numbers(tmp_path: Path, rng: np.random.Generator) -> None:
    q = rng.uniform(-3, 3, size=(T, 4)) * np.array([1, 1e-6, 1e3, 1])
    path = TrajectorySink().write(_result(q), _context(tmp_path))[1]
    with open(path, newline="") as f:
        header = next(csv.reader(f))
    assert header == ["t", *NAMES]
    table = np.loadtxt(path, delimiter=",", skiprows=1)
    assert table.shape == (T, 5)
    np.testing.assert_allclose(table[:, 0], np.arange(T) / 30.0, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(table[:, 1:], q, rtol=1e-8)


def _strict_json(text: str) -> Any:
    """Parse RFC 8259 JSON: a bare NaN or Infinity is an error."""
    return json.loads(text, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))


def test_metrics_json_writes_undefined_metrics_as_null(tmp_path: Path) -> None:
    metrics = {
        "frames": T,
        "sequence": "hello",
        "temporal.max_joint_step_deg": np.float64(1.5),
        "validation.joint_limit_violations": np.int64(0),
        "hands.grasp_onset_frame": float("nan"),
        "validation.min_clearance_m": np.float64(np.inf),
    }
    path = MetricsSink().write(_result(np.zeros((T, 4)), metrics=metrics), _context(tmp_path))[0]
    strict = _strict_json(path.read_text())  # before: a bare NaN, which this parser rejects
    assert list(strict) == list(metrics)
    assert strict["frames"] == T and strict["temporal.max_joint_step_deg"] == 1.5
    assert strict["validation.joint_limit_violations"] == 0
    assert strict["hands.grasp_onset_frame"] is None
    assert strict["validation.min_clearance_m"] is None
    loaded = loads_json(path.read_text())  # the project's readers see NaN again
    assert math.isnan(loaded["hands.grasp_onset_frame"]) and loaded["frames"] == T


def test_report_lists_stages_metrics_reasons_and_warnings(tmp_path: Path) -> None:
    metrics = {
        "frames": T,
        "sequence": "hello",
        "temporal.max_joint_step_deg": 2.0,
        "hands.grasp_onset_frame": float("nan"),
        "truth.wrist_mm_mean": float("nan"),
        "timing.ik_s": 0.25,
    }
    converged = np.array([True, False, True, True, True, True])
    result = _result(
        np.zeros((T, 4)),
        metrics=metrics,
        nan_reasons={"hands.grasp_onset_frame": "a signing sequence has no grasp"},
        converged=converged,
    )
    path = ReportSink().write(result, _context(tmp_path))[0]
    text = path.read_text()
    assert "GaussianFilter(sigma_frames=1.25" in text
    assert "filter.sigma_frames" in text and "_target_" not in text
    assert "toybot" in text
    for heading in ("### Temporal regularity", "### Hands", "### Timing", "### Sequence"):
        assert heading in text
    assert text.index("### Temporal regularity") < text.index("### Timing")
    assert "| temporal.max_joint_step_deg | 2 |" in text
    assert "undefined: a signing sequence has no grasp" in text
    # every NaN metric says why, or is flagged as missing its reason
    assert "truth.wrist_mm_mean | NaN | undefined: no reason recorded" in text
    assert "NaN metrics without a recorded reason: truth.wrist_mm_mean" in text
    for note in (
        "something the engine noticed",
        "hand 2D missing on frame 3",
        "bridged 2 frames",
        "left elbow direction unobservable",
        "'four' -> 'open'",
        "did not converge on 1 of 6 frames: 1",
    ):
        assert note in text


def test_report_shows_each_warning_once_and_the_target_info(tmp_path: Path) -> None:
    result = _result(np.zeros((T, 4)))
    # Notes travel downstream: the reconstruction keeps the observer's, the engine's
    # warnings gather the stages' notes.
    motion = dataclasses.replace(
        result.motion, notes=(*result.observations.notes, *result.motion.notes)
    )
    targets = dataclasses.replace(
        result.targets, info=("target frame: the person's torso", "palm calibration frames: x")
    )
    warnings = [*result.warnings, *motion.notes, *targets.notes, *result.hands.notes]
    result = dataclasses.replace(result, motion=motion, targets=targets, warnings=warnings)
    text = ReportSink().render(result, _context(tmp_path))
    for note in (*warnings, *result.observations.notes):
        assert text.count(note) == 1, note
    assert "- **observations**: hand 2D missing on frame 3" in text  # under its first source
    header = text[: text.index("## What ran")]
    assert "- target frame: the person's torso" in header
    assert "- palm calibration frames: x" in header


def test_report_puts_the_truth_beside_the_self_report(tmp_path: Path) -> None:
    metrics: dict[str, Any] = {"frames": T, "sequence": "hello"}
    for i, prefix in enumerate(("retarget", "truth", "truth.camera")):
        for stem in ("upper_arm_deg", "forearm_deg", "elbow_bend_dir_deg", "palm_deg"):
            metrics[f"{prefix}.{stem}_mean"] = 1.0 + i
            metrics[f"{prefix}.{stem}_p95"] = 10.0 + i
    text = ReportSink().render(_result(np.zeros((T, 4)), metrics=metrics), _context(tmp_path))
    assert "### Self-report and truth" in text
    assert "| upper arm | 1 / 10 | 2 / 11 | 3 / 12 |" in text
    assert "| elbow bend dir | 1 / 10 | 2 / 11 | 3 / 12 |" in text
    # Without truth there is no such table.
    plain = ReportSink().render(_result(np.zeros((T, 4))), _context(tmp_path))
    assert "Self-report and truth" not in plain


def test_default_sinks_write_every_output_atomically(tmp_path: Path) -> None:
    context = _context(tmp_path)
    written = [
        p for sink in default_sinks() for p in sink.write(_result(np.zeros((T, 4))), context)
    ]
    names = sorted(p.name for p in written)
    assert names == ["metrics.json", "report.md", "trajectory.csv", "trajectory.npz"]
    assert sorted(p.name for p in context.sequence_dir.iterdir()) == names  # no temp files


def test_empty_trajectory_writes_header_only(tmp_path: Path) -> None:
    path = TrajectorySink().write(_result(np.zeros((0, 4))), _context(tmp_path))[1]
    assert path.read_text() == "t," + ",".join(NAMES) + "\n"
