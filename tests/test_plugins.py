"""The plugin mechanism: entry points -> pluggy -> ConfigStore -> Hydra selection."""

from __future__ import annotations

import inspect
import subprocess
import sys
import types
from dataclasses import dataclass
from pathlib import Path

import pluggy
import pytest

from retarget_framework.errors import PluginError
from retarget_framework.plugins import (
    GROUPS,
    ConfigEntry,
    hookimpl,
    hookspecs,
    options,
    register_configs,
    registered_entries,
)
from retarget_framework.plugins.manager import plugin_manager

FIXTURE_DIST = Path(__file__).parent / "fixtures" / "plugin_dist"


def test_every_hook_is_documented_with_its_arguments() -> None:
    pm = plugin_manager()
    specs = [n for n in dir(pm.hook) if n.startswith(hookspecs.PROJECT)]
    assert specs == ["retarget_framework_register"]
    for name in specs:
        spec = getattr(hookspecs, name)
        assert spec.__doc__ and spec.__doc__.strip().count("\n") == 0, name
        assert list(inspect.signature(spec).parameters) == []


def test_builtins_register_through_entry_points() -> None:
    dists = {r.distribution for r in registered_entries()}
    assert "retarget-framework" in dists
    for group, name in [
        ("observer", "demo"),
        ("robot", "haier_s01"),
        ("solver", "pinocchio"),
        ("solver", "placo"),
        ("targets", "relative_geometry"),
        ("targets", "absolute_position"),
        ("filter", "gaussian"),
        ("resample", "resample"),
    ]:
        assert name in options(group), (group, name)


def test_every_entry_instantiates() -> None:
    from hydra.utils import get_class, instantiate
    from omegaconf import OmegaConf

    for reg in registered_entries():
        cfg = OmegaConf.structured(reg.entry.node)
        if OmegaConf.missing_keys(cfg):
            # Needs user input (e.g. observer.path=???); its target must still resolve, and
            # the plugin's own tests instantiate it with that input.
            assert isinstance(get_class(cfg._target_), type), reg.entry
            continue
        obj = instantiate(cfg, _convert_="all")
        assert type(obj).__name__ in repr(obj), reg.entry


def test_misspelt_hook_fails_loudly() -> None:
    module = types.ModuleType("misspelt_plugin")

    @hookimpl
    def retarget_framework_regster() -> list[ConfigEntry]:  # the typo under test
        return []

    module.retarget_framework_regster = retarget_framework_regster  # type: ignore[attr-defined]
    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    pm.register(module)
    with pytest.raises(pluggy.PluginValidationError, match="regster"):
        pm.check_pending()


def test_config_entry_rejects_frozen_and_untargeted_nodes() -> None:
    @dataclass(frozen=True)
    class Frozen:
        _target_: str = "x.Y"

    @dataclass
    class NoTarget:
        value: int = 0

    with pytest.raises(PluginError, match="frozen"):
        ConfigEntry("robot", "frozen", Frozen, "")
    with pytest.raises(PluginError, match="_target_"):
        ConfigEntry("robot", "untargeted", NoTarget, "")
    with pytest.raises(PluginError, match="valid groups"):
        ConfigEntry("robots", "typo", NoTarget, "")
    assert "robot" in GROUPS


def test_hydra_composes_a_selection() -> None:
    from hydra import compose, initialize_config_module

    register_configs()
    with initialize_config_module(config_module="retarget_conf", version_base="1.3"):
        cfg = compose("config", overrides=["+robot=haier_s01", "+solver=pinocchio"])
    assert cfg.robot._target_.endswith("HaierS01")
    assert cfg.solver._target_.endswith("PinocchioSolver")
    assert cfg.filter.sigma_frames == 1.25


@pytest.mark.slow
def test_out_of_tree_plugin_is_installed_and_selected(tmp_path: Path) -> None:
    pip = [sys.executable, "-m", "pip"]
    subprocess.run(
        [*pip, "install", "-q", "--no-deps", "--no-build-isolation", str(FIXTURE_DIST)],
        check=True,
    )
    try:
        listing = subprocess.run(
            [
                sys.executable,
                "-c",
                "from retarget_framework.cli import plugins_main; plugins_main()",
            ],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        assert "lab_s01" in listing and "retarget-test-plugin" in listing
        run = subprocess.run(
            [
                sys.executable,
                "-c",
                "from retarget_framework.cli import main; main()",
                "+robot=lab_s01",
                "+solver=pinocchio",
                "observer.sequence=thank_you",
                f"output.dir={tmp_path}",
                "progress=false",
            ],
            capture_output=True,
            text=True,
        )
        assert run.returncode == 0, run.stderr
        assert (tmp_path / "thank_you" / "trajectory.npz").is_file()
    finally:
        subprocess.run([*pip, "uninstall", "-q", "-y", "retarget-test-plugin"], check=True)
