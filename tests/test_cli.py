"""The command line as a user runs it (subprocesses of the installed console scripts)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_commands import PLUGINS, REPORT, RETARGET, run_command


def test_bare_retarget_lists_robots_and_solvers() -> None:
    out = run_command(*RETARGET)
    assert out.returncode != 0
    assert "+robot=<name>" in out.stderr and "'haier_s01'" in out.stderr
    assert "'pinocchio'" in out.stderr and "'placo'" in out.stderr


def test_unknown_robot_lists_valid_ones() -> None:
    out = run_command(*RETARGET, "+robot=haier_s02", "+solver=placo")
    assert out.returncode != 0
    assert "unknown robot 'haier_s02'" in out.stderr and "'haier_s01'" in out.stderr


def test_unknown_solver_lists_valid_ones() -> None:
    out = run_command(*RETARGET, "+robot=haier_s01", "+solver=ikfast")
    assert out.returncode != 0
    assert "unknown solver 'ikfast'" in out.stderr and "'pinocchio'" in out.stderr


@pytest.mark.parametrize(
    ("typo", "hint"),
    [
        ("+solvr=placo", "did you mean +solver?"),
        ("+experimnt=ablation_palm", "did you mean +experiment?"),
        ("+reconstrction.weights.body=2", "did you mean +reconstruction?"),
    ],
)
def test_an_appended_typo_fails_before_anything_runs(tmp_path: Path, typo: str, hint: str) -> None:
    """Hydra appends an unknown ``+key`` silently: these ran to exit 0 without the intended
    choice. Also inside a sweep (the key is checked, not the values)."""
    for sweep in ([], ["-m"]):
        out = run_command(
            *RETARGET, *sweep, "+robot=haier_s01", "+solver=batched", typo, f"output.dir={tmp_path}"
        )
        assert out.returncode == 2, out.stderr[-2000:]
        assert hint in out.stderr and "is not a config group or option" in out.stderr
        assert "Traceback" not in out.stderr
    assert not any(tmp_path.iterdir())


def test_an_input_error_is_printed_once_and_logged(tmp_path: Path) -> None:
    """The console shows one `error:` line (it showed a log line with the same text too);
    the run's cli.log keeps the error."""
    out = run_command(*RETARGET, "+robot=haier_s01", "+solver=batched", "observer=video",
               "observer.path=/dev/zero", f"hydra.run.dir={tmp_path / 'run'}")  # fmt: skip
    assert out.returncode == 1
    console = out.stdout + out.stderr
    assert console.count("is a character device") == 1 and "error: observer.path=" in out.stderr
    assert "is a character device" in (tmp_path / "run" / "cli.log").read_text()


def test_help_is_the_products_page() -> None:
    """Hydra's generic page ("powered by Hydra", internal base_* entries) is replaced by the
    product's: groups with their installed options and defaults, how to set options,
    examples; Hydra's own stays at --hydra-help."""
    out = run_command(*RETARGET, "--help")
    assert out.returncode == 0, out.stderr
    page = out.stdout
    assert "groups and their installed options" in page and "base_" not in page
    assert "powered by Hydra" not in page and "--hydra-help" in page
    assert "[unified]" in page and "haier_s01" in page and "ablation_palm" in page
    assert "retarget +robot=haier_s01 +solver=placo" in page
    assert run_command(*RETARGET, "--hydra-help").returncode == 0


def test_plugins_listing() -> None:
    out = run_command(*PLUGINS)
    assert out.returncode == 0
    lines = out.stdout.splitlines()
    assert lines[0].split()[:3] == ["group", "name", "provider"]
    assert any(line.split()[:3] == ["robot", "haier_s01", "retarget-framework"] for line in lines)


def test_plugins_listing_of_an_unknown_group_is_a_usage_error() -> None:
    """Before: exit 0 and an empty table, as if no plugin of the group were installed."""
    out = run_command(*PLUGINS, "--group", "nosuch")
    assert out.returncode == 2 and out.stdout == ""
    assert "unknown group 'nosuch'; valid groups: " in out.stderr
    assert "'robot'" in out.stderr and "'solver'" in out.stderr


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["pinocchio", "placo"])
def test_main_job_writes_the_output_contract(solver: str, tmp_path: Path) -> None:
    out = run_command(
        *RETARGET,
        "+robot=haier_s01",
        f"+solver={solver}",
        "observer.sequence=person",
        f"output.dir={tmp_path}",
        "progress=false",
    )
    assert out.returncode == 0, out.stderr
    seq = tmp_path / "person"
    with np.load(seq / "trajectory.npz", allow_pickle=False) as npz:
        q, names = npz["q"], npz["names"]
        assert q.shape[1] == 26 and len(names) == 26 and np.all(np.isfinite(q))
        assert float(npz["fps"]) == 30.0 and npz["t"].shape == (q.shape[0],)
    header = (seq / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "t" and header[1:] == list(names)
    metrics = json.loads((seq / "metrics.json").read_text())
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["sequences"]["person"]["frames"] == metrics["frames"] == q.shape[0]
    assert metrics["validation.joint_limit_violations"] == 0
    assert metrics["retarget.height_order_agreement"] == 1.0
    report = (seq / "report.md").read_text()
    assert "## What ran" in report
    assert not (tmp_path / "INCOMPLETE").exists()
    # Every file that shows the metrics shows the same sink time (and the report says in
    # which frame the targets were and which frames calibrated the palms).
    sinks_s = metrics["timing.sinks_s"]
    assert sinks_s > 0 and summary["sequences"]["person"]["timing.sinks_s"] == sinks_s
    assert f"| timing.sinks_s | {sinks_s:.6g} |" in report
    assert "- target frame: the person's torso" in report
    assert "- palm calibration frames: left " in report

    # A second run into the same directory never overwrites the first.
    first = (seq / "trajectory.npz").read_bytes()
    again = run_command(
        *RETARGET,
        "+robot=haier_s01",
        f"+solver={solver}",
        "observer.sequence=person",
        f"output.dir={tmp_path}",
        "progress=false",
    )
    assert again.returncode == 0, again.stderr
    assert (seq / "trajectory.npz").read_bytes() == first
    assert (tmp_path.parent / f"{tmp_path.name}-1" / "person" / "trajectory.npz").is_file()


def _strict_json(text: str) -> Any:
    """Parse RFC 8259 JSON: a bare NaN or Infinity is an error."""
    return json.loads(text, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))


@pytest.mark.slow
def test_every_json_file_of_a_run_and_its_report_is_strict_json(tmp_path: Path) -> None:
    """Undefined metrics are ``null`` (before: bare ``NaN``, which strict parsers such as
    ``JSON.parse`` and ``jq`` reject), their reasons in report.md; retarget-report reads
    them back as NaN."""
    out = tmp_path / "run"
    run = run_command(
        *RETARGET,
        *("+robot=haier_s01", "+solver=batched", "solver.library_size=256", "solver.workers=1"),
        *("reconstruction=framewise", "repair=none", "~sinks.rerun", "~sinks.video"),
        *("observer.sequence=person", f"output.dir={out}", "progress=false"),
    )
    assert run.returncode == 0, run.stderr
    report = run_command(*REPORT, str(out), "--resamples", "200")
    assert report.returncode == 0, report.stderr
    files = sorted(out.rglob("*.json"))
    names = [p.relative_to(out).as_posix() for p in files]
    assert names == ["person/metrics.json", "report.json", "summary.json"]
    parsed = {name: _strict_json(p.read_text()) for name, p in zip(names, files, strict=True)}
    metrics = parsed["person/metrics.json"]
    undefined = sorted(k for k, v in metrics.items() if v is None)
    assert "task.wrist_approach_deg" in undefined  # a sign has no grasp to approach
    assert parsed["summary.json"]["sequences"]["person"] == metrics
    reasons = (out / "person" / "report.md").read_text()
    assert all(f"| {key} | NaN | undefined:" in reasons for key in undefined)
    from retarget_framework.report import load_sweep

    (variant,) = load_sweep(out)
    assert all(math.isnan(variant.sequences["person"][key]) for key in undefined)


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        ("solver.candidatez=3", "'candidatez' not in"),
        ("solver.candidates=many", "could not be converted to Integer"),
        ("filter.sigma_frames=abc", "could not be converted"),
    ],
)
def test_bad_option_names_the_path_and_the_valid_options(override: str, expected: str) -> None:
    out = run_command(*RETARGET, "+robot=haier_s01", "+solver=pinocchio", override)
    assert out.returncode != 0
    assert expected in out.stderr
    group = override.split(".")[0]
    assert f"valid options of {group}:" in out.stderr


def test_gl_backend_defaults_to_software_rendering_without_a_display(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import ctypes.util
    import os

    from retarget_framework.cli import default_gl_backend

    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    default_gl_backend()
    expected = "osmesa" if ctypes.util.find_library("OSMesa") else "egl"
    assert os.environ["MUJOCO_GL"] == expected
    monkeypatch.setenv("MUJOCO_GL", "glfw")
    default_gl_backend()
    assert os.environ["MUJOCO_GL"] == "glfw"  # the user's choice is kept


def test_third_party_info_lines_are_quiet_unless_verbose() -> None:
    """Every run printed OpenGL's "No OpenGL_accelerate module loaded" INFO line."""
    import logging

    from retarget_framework.cli import quiet_libraries

    child = logging.getLogger("OpenGL.acceleratesupport")
    root_level = logging.getLogger().level
    logging.getLogger().setLevel(logging.INFO)
    try:
        quiet_libraries(verbose=False)
        assert not child.isEnabledFor(logging.INFO) and child.isEnabledFor(logging.WARNING)
        assert logging.getLogger("retarget").isEnabledFor(logging.INFO)
        quiet_libraries(verbose=True)
        assert child.isEnabledFor(logging.INFO)
    finally:
        logging.getLogger().setLevel(root_level)
        quiet_libraries(verbose=False)


@pytest.mark.parametrize(
    ("sweep", "message"),
    [
        ("solver.continuity=none,viterbbi", "sweep value solver.continuity=viterbbi"),
        ("solvr.continuity=none,viterbi", "Key 'solvr' not in"),
        ("filter=gaussian,gausian", "unknown filter 'gausian'"),
        ("filter.sigma_frames=1.0,-2", "sweep value filter.sigma_frames=-2"),
    ],
)
def test_a_sweep_with_a_bad_value_fails_before_any_job(
    tmp_path: Path, sweep: str, message: str
) -> None:
    """Every swept value is composed and its stage built first: the typo is named, exit 2,
    and Hydra never creates the sweep directory (no multirun.yaml, no job 0 results)."""
    sweep_dir = tmp_path / "sweep"
    out = run_command(*RETARGET, "-m", "+robot=haier_s01", "+solver=placo", sweep,
               "observer.sequence=person", f"hydra.sweep.dir={sweep_dir}")  # fmt: skip
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
    assert message in out.stderr
    assert not sweep_dir.exists()
