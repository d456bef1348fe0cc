"""The run's config schema (retarget_framework/config.py): the run settings, then one field
per row of the stage table; unfrozen, typed, and stored for Hydra with its resolver."""

from __future__ import annotations

import dataclasses
import os

import pytest
from omegaconf import OmegaConf
from omegaconf.errors import ValidationError

from retarget_framework.config import OutputConfig, RunConfig, register_schemas
from retarget_framework.stages.table import STAGES

RUN_SETTINGS = ["seed", "progress", "verbose", "output", "experiment", "conditioning"]


def test_the_schema_is_the_run_settings_then_every_stage_in_table_order() -> None:
    names = [f.name for f in dataclasses.fields(RunConfig)]
    assert names == RUN_SETTINGS + [s.config_key for s in STAGES]
    run = RunConfig()
    assert all(getattr(run, s.config_key) is None for s in STAGES)  # chosen by the defaults
    assert (run.seed, run.progress, run.verbose) == (0, True, False)
    assert run.output == OutputConfig(dir=None, video=False, rerun=False)


def test_overrides_apply_and_are_type_checked() -> None:
    cfg = OmegaConf.structured(RunConfig)
    cfg.seed = 3
    cfg.output.video = True  # unfrozen: a command line can set it
    assert cfg.seed == 3 and cfg.output.video is True
    with pytest.raises(ValidationError):
        cfg.seed = "three"
    with pytest.raises(ValidationError):
        OmegaConf.merge(cfg, {"output": {"rerun": "maybe"}})


def test_registration_stores_the_schema_and_the_run_directory_resolver() -> None:
    from hydra.core.config_store import ConfigStore

    register_schemas()
    stored = ConfigStore.instance().load("run_schema.yaml")
    assert stored.provider == "retarget_framework"
    assert list(stored.node) == RUN_SETTINGS + [s.config_key for s in STAGES]
    assert OmegaConf.create({"pid": "${retarget.pid:}"}).pid == os.getpid()
