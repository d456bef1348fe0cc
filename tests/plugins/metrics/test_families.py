"""The metric families (plugins/metrics/families.py): each fills its own keys, a family
can be dropped, and the round-trip count is taken where no repairer took it."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from retarget_framework.api import Retargeter
from retarget_framework.errors import ConfigError
from retarget_framework.stages import SequenceResult
from retarget_plugins.metrics.families import RoundTripFamily, config_entries
from retarget_plugins.observers.demo import DemoObserver
from retarget_plugins.reconstruction.framewise import Framewise
from retarget_plugins.repair.roundtrip import (
    INTERPOLATED,
    OUTLIERS_AFTER,
    OUTLIERS_BEFORE,
    detect,
)

BASE = ["+robot=haier_s01", "+solver=batched", "observer.sequence=name", "progress=false"]
PREFIXES = {
    "retarget": ("retarget.",),
    "truth_retarget": ("truth.",),
    "task": ("task.",),
    "temporal": ("temporal.",),
    "hands": ("hands.",),
    "reconstruction": ("reconstruction.",),
    "truth_reconstruction": ("truth.",),
    "roundtrip": ("reconstruction.roundtrip_",),
}


def _metrics(tmp_path: Path, *overrides: str) -> dict:
    with Retargeter([*BASE, *overrides]) as rt:
        summary = rt.run(tmp_path / "run")
    return json.loads((Path(summary["output_dir"]) / "name" / "metrics.json").read_text())


def test_every_family_is_registered_and_the_run_lists_them_in_order(tmp_path: Path) -> None:
    assert [e.name for e in config_entries()] == list(PREFIXES)
    with Retargeter(BASE) as rt:
        assert list(rt.pipeline.metrics) == list(PREFIXES)  # conf/config.yaml's order


def test_a_dropped_family_leaves_no_key_and_the_others_stay(tmp_path: Path) -> None:
    full = _metrics(tmp_path / "full")
    without = _metrics(tmp_path / "without", "~metrics.task", "~metrics.temporal")
    assert any(k.startswith("task.") for k in full)
    assert not any(k.startswith(("task.", "temporal.")) for k in without)
    kept = {k for k in full if not k.startswith(("task.", "temporal.", "timing."))}
    assert kept == {k for k in without if not k.startswith("timing.")}
    assert all(without[k] == full[k] or k.startswith("timing.") for k in kept)


def test_the_outliers_are_counted_alike_with_and_without_a_repairer(tmp_path: Path) -> None:
    repaired = _metrics(tmp_path / "roundtrip")
    unrepaired = _metrics(tmp_path / "none", "repair=none")
    assert repaired[OUTLIERS_BEFORE] == unrepaired[OUTLIERS_BEFORE] > 0
    assert unrepaired[OUTLIERS_AFTER] == unrepaired[OUTLIERS_BEFORE]  # nothing was repaired
    assert repaired[OUTLIERS_AFTER] < repaired[OUTLIERS_BEFORE]
    assert repaired[INTERPOLATED] == repaired[OUTLIERS_BEFORE] and INTERPOLATED not in unrepaired


def _result_with(motion, before_repair=None) -> SequenceResult:  # type: ignore[no-untyped-def]
    fields = {f.name: None for f in dataclasses.fields(SequenceResult) if f.init}
    return SequenceResult(
        **{**fields, "motion": motion, "motion_before_repair": before_repair, "metrics": {}}
    )


def test_the_roundtrip_family_counts_an_injected_outlier_before_and_after() -> None:
    obs = DemoObserver(sequence="thank_you", fps=15.0, perception="exact").observe("thank_you")
    clean = Framewise().reconstruct(obs)
    hands = clean.hands.copy()
    R = Rotation.from_rotvec([0.0, 1.6, 0.0]).as_matrix()
    hands[25, 1] = hands[25, 1, :1] + (hands[25, 1] - hands[25, 1, :1]) @ R.T
    broken = dataclasses.replace(clean, hands=hands)
    found = int(detect(broken).sum())
    assert found > 0
    family = RoundTripFamily()
    assert family.measure(_result_with(clean)).values == {OUTLIERS_BEFORE: 0, OUTLIERS_AFTER: 0}
    assert family.measure(_result_with(broken)).values == {
        OUTLIERS_BEFORE: found,
        OUTLIERS_AFTER: found,
    }
    assert family.measure(_result_with(clean, before_repair=broken)).values == {
        OUTLIERS_BEFORE: found,
        OUTLIERS_AFTER: 0,
    }


def test_the_roundtrip_familys_bad_option_is_named() -> None:
    with pytest.raises(ConfigError, match=r"metrics\.roundtrip\.detector needs jump > 0"):
        RoundTripFamily(detector={"jump": -1.0})
    np.testing.assert_equal(RoundTripFamily().detector.max_span, 3)
