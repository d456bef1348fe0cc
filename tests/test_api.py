"""The public API (retarget_framework.api): the README's example runs, and the stages it
exposes reproduce what a run computes."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from retarget_framework.api import Retargeter, compose, score
from retarget_framework.errors import ConfigError

README = Path(__file__).parents[1] / "README.md"


def _readme_example() -> str:
    text = README.read_text()
    m = re.search(r"<!-- api-example -->\n```python\n(?P<code>.*?)```", text, re.S)
    assert m, "README.md has no <!-- api-example --> block"
    return m.group("code")


def test_the_readme_example_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = _readme_example()
    assert '"outputs/api"' in code
    exec(compile(code.replace('"outputs/api"', repr(str(tmp_path / "api"))), "README", "exec"), {})
    assert re.search(r"upper arm \d+\.\d\d deg", capsys.readouterr().out)
    summary = json.loads((tmp_path / "api" / "summary.json").read_text())
    assert list(summary["sequences"]) == ["thank_you"]
    assert (tmp_path / "api" / "thank_you" / "trajectory.npz").is_file()


def test_the_stages_reproduce_the_run_without_conditioning(tmp_path: Path) -> None:
    """With the filter, the limits and the clearance off, a run's trajectory is the IK's
    solution: the API's stages give it exactly, and score() gives the run's metrics."""
    overrides = [
        "+robot=haier_s01",
        "+solver=batched",
        "observer.sequence=thank_you",
        "filter=none",
        "limits=none",
        "clearance=none",
    ]
    with Retargeter(overrides) as rt:
        motion = rt.reconstruct(rt.observe("thank_you"))
        targets = rt.targets(motion)
        solution = rt.solve(targets)
        metrics = score(solution.q_arms, targets, motion, rt.robot)
        rt.run(tmp_path / "run")
    q = np.load(tmp_path / "run" / "thank_you" / "trajectory.npz")["q"]
    np.testing.assert_array_equal(q[:, : rt.robot.arm_dof], solution.q_arms)
    written = json.loads((tmp_path / "run" / "thank_you" / "metrics.json").read_text())
    for key in (
        "retarget.upper_arm_deg_mean",
        "retarget.forearm_deg_p95",
        "retarget.palm_deg_mean",
    ):
        assert metrics[key] == pytest.approx(written[key], rel=1e-12), key


def test_a_misspelt_option_is_refused_naming_it() -> None:
    with pytest.raises(ConfigError, match=r"filter\.sigma_frame"):
        compose(["+robot=haier_s01", "+solver=batched", "filter.sigma_frame=2"])
