"""The stage table (retarget_framework/stages/table.py): every group once, and what is
derived from it."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from hydra.utils import get_class
from omegaconf import OmegaConf

from retarget_framework.api import build_stage
from retarget_framework.config import RunConfig
from retarget_framework.engine import Pipeline
from retarget_framework.errors import ConfigError
from retarget_framework.plugins import GROUPS, registered_entries
from retarget_framework.stages.table import STAGES, TIMED_STAGES


def test_every_group_is_a_row_and_its_derivations_follow() -> None:
    groups = [s.group for s in STAGES]
    assert len(groups) == len(set(groups))
    assert list(GROUPS) == groups  # the plugin entries' groups
    fields = {f.name for f in dataclasses.fields(RunConfig)}
    assert {s.config_key for s in STAGES} <= fields  # the run schema
    pipeline_fields = {f.name for f in dataclasses.fields(Pipeline)}
    built = {s.attribute for s in STAGES if s.cardinality != "component"}
    assert built <= pipeline_fields
    assert TIMED_STAGES[0] == "observe" and TIMED_STAGES[-1] == "sinks"


@pytest.mark.parametrize(
    "registered", registered_entries(), ids=lambda r: f"{r.entry.group}/{r.entry.name}"
)
def test_every_option_builds_its_groups_abc(registered) -> None:  # type: ignore[no-untyped-def]
    """What the run checks when it builds an option, for every installed one."""
    abc = {s.group: s.abc for s in STAGES}[registered.entry.group]
    target = get_class(registered.entry.node._target_)
    assert issubclass(target, abc), (target, abc)


def test_an_option_that_builds_another_stage_is_refused() -> None:
    node = OmegaConf.create({"_target_": "retarget_plugins.filters.smoothing.IdentityFilter"})
    with pytest.raises(ConfigError, match=r"builds IdentityFilter, which is not a Reconstructor"):
        build_stage(node, "reconstruction")
    assert build_stage(node, "filter").__class__.__name__ == "IdentityFilter"


CONF = Path(__file__).parents[1] / "conf"


def test_every_group_has_a_conf_folder_with_a_preset_of_every_built_in_option() -> None:
    """conf/<group>/<name>.yaml for each option this project ships: where its options
    are read and copied from; each preset extends its schema (``base_<name>``)."""
    for s in STAGES:
        assert (CONF / s.group).is_dir(), s.group
    built_in = [r for r in registered_entries() if r.plugin.startswith("builtin_")]
    assert built_in
    for r in built_in:
        preset = CONF / r.entry.group / f"{r.entry.name}.yaml"
        assert preset.is_file(), preset
        defaults = OmegaConf.load(preset).get("defaults", [])
        assert f"base_{r.entry.name}" in defaults, (preset, defaults)
