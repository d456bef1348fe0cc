"""The experiment presets under conf/experiment: each composes and sweeps its variants,
and a small real sweep through `retarget -m` feeds `retarget-report`."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

EXPERIMENTS = {
    "ablation_targets": {"targets": ["absolute_position", "relative_geometry"]},
    "ablation_bilateral": {"targets.bilateral": ["false", "true"]},
    "ablation_palm": {"targets.palm_calibration": ["false", "true"]},
    "ablation_frame": {"targets.frame": ["camera", "torso"]},
    "ablation_continuity": {"solver.continuity": ["none", "viterbi"]},
    "ablation_body3d": {"reconstruction.weights.body_3d": ["0", "1"]},
    "ablation_gaussian": {"filter": ["none", "gaussian"]},
    "ablation_reconstruction": {
        "reconstruction": ["framewise", "video_level", "late_fusion", "unified"]
    },
    "ablation_repair": {"repair": ["none", "roundtrip"]},
}
RETARGET = [sys.executable, "-c", "from retarget_framework.cli import main; main()"]
REPORT = [sys.executable, "-c", "from retarget_framework.report import main; main()"]


def _compose(experiment: str):
    from hydra import compose, initialize_config_module

    from retarget_framework.plugins import register_configs

    register_configs()
    with initialize_config_module("retarget_conf", version_base="1.3"):
        return compose(
            "config",
            overrides=["+robot=haier_s01", "+solver=placo", f"+experiment={experiment}"],
            return_hydra_config=True,
        )


_MISSING = object()


@pytest.mark.parametrize("experiment", sorted(EXPERIMENTS))
def test_preset_sweeps_its_variants(experiment: str) -> None:
    from retarget_framework.plugins import options

    ((key, values),) = EXPERIMENTS[experiment].items()
    group = key.split(".")[0]
    missing = [v for v in values if "." not in key and v not in options(group)]
    if missing:
        pytest.skip(f"{group} options {missing} are not registered yet (issue 3)")
    cfg = _compose(experiment)
    params = dict(cfg.hydra.sweeper.params)
    assert list(params) == [key]
    assert [v.strip() for v in str(params[key]).split(",")] == values
    if "." in key:  # a field of the selected stage: it must exist in its schema
        assert OmegaConf.select(cfg, key, default=_MISSING) is not _MISSING, key


@pytest.mark.parametrize("experiment", sorted(EXPERIMENTS))
def test_preset_declares_the_comparisons_of_what_it_sweeps(experiment: str) -> None:
    """retarget-report's named rows come from the preset: each comparison it declares is of
    the swept key, between two of the swept values, with a headline of metric keys."""
    from retarget_framework.report import comparisons_of

    cfg = _compose(experiment)
    ((key, values),) = EXPERIMENTS[experiment].items()
    declared = comparisons_of(cfg, experiment)
    assert declared, f"{experiment} declares no experiment.comparisons"
    for c in declared:
        assert c.key == key, (c.name, c.key)
        assert c.baseline in values and c.variant in values, (c.name, c.baseline, c.variant)
        assert c.table in {"I", "II", "III", "repair"}
        assert c.headline and all("." in m for m in c.headline), c.headline


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*args], capture_output=True, text=True, timeout=900)


@pytest.mark.slow
def test_a_small_sweep_reproduces_the_palm_table(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    out = _run(
        *RETARGET,
        "-m",
        "+robot=haier_s01",
        "+solver=pinocchio",
        "+experiment=ablation_palm",
        "observer.sequence=thank_you,grasp_right_mid",
        "progress=false",
        "hydra/launcher=joblib",
        f"hydra.sweep.dir={sweep}",
    )
    assert out.returncode == 0, out.stderr[-3000:]
    # Four jobs: two variants x two sequences (one sequence each).
    assert len(list(sweep.glob("*/summary.json"))) == 4
    # Two paired sequences: below the default --min-n, lowered on purpose for this check.
    report = _run(*REPORT, str(sweep), "--trace-sequence", "thank_you", "--min-n", "2")
    assert report.returncode == 0, report.stderr
    rows = json.loads((sweep / "report.json").read_text())
    palm = next(
        r
        for r in rows
        if r["comparison"] == "Palm calibration" and r["metric"] == "retarget.palm_deg_mean"
    )
    assert palm["n"] == 2 and palm["ci_low"] <= palm["mean_diff"] <= palm["ci_high"]
    assert palm["mean_diff"] > 0  # calibration lowers the palm error
    md = (sweep / "report.md").read_text()
    assert "## Table II" in md and "## Task level" in md and "## Simulation validation" in md
    assert (sweep / "paired_palm_calibration.png").stat().st_size > 1000
    assert (sweep / "trace_palm_calibration_thank_you.png").stat().st_size > 1000


@pytest.mark.slow
@pytest.mark.skipif(
    importlib.util.find_spec("ray") is None
    or importlib.util.find_spec("hydra_plugins.hydra_ray_launcher") is None,
    reason="the Ray launcher needs the optional `ray` extra (pip install -e '.[ray]'), "
    "which is not installed",
)
def test_ray_launcher_runs_a_sweep_on_a_local_ray_instance(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    out = _run(
        *RETARGET,
        "-m",
        "+robot=haier_s01",
        "+solver=pinocchio",
        "+experiment=ablation_palm",
        "observer.sequence=person",
        "progress=false",
        "hydra/launcher=ray_local",
        f"hydra.sweep.dir={sweep}",
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert len(list(sweep.glob("*/summary.json"))) == 2
