"""The plugin mechanism: entry points -> pluggy -> ConfigStore -> Hydra selection.

A broken plugin is isolated: a distribution whose entry point fails to import, validate
or register is set aside with its distribution, entry-point name and cause, and the
others load. Tested on throwaway distributions: a ``*.dist-info`` directory (METADATA and
entry_points.txt) and a module beside it on ``sys.path``, which ``importlib.metadata``
discovers like an installed package (in this process, and on ``PYTHONPATH`` for the real
command lines).
"""

from __future__ import annotations

import importlib
import inspect
import os
import subprocess
import sys
import textwrap
import types
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pluggy
import pytest
from cli_commands import PLUGINS, QUICK_STAGES, RETARGET

from retarget_framework.errors import PluginError
from retarget_framework.plugins import (
    GROUPS,
    ConfigEntry,
    broken_plugins,
    forget_plugins,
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
    assert specs == ["retarget_framework_check_robot", "retarget_framework_register"]
    arguments = {
        "retarget_framework_check_robot": ["description"],
        "retarget_framework_register": [],
    }
    for name in specs:
        spec = getattr(hookspecs, name)
        assert spec.__doc__, name
        assert list(inspect.signature(spec).parameters) == arguments[name]
        for argument in arguments[name]:
            assert f"``{argument}``" in spec.__doc__, (name, argument)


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


def test_registration_imports_no_heavy_library() -> None:
    """Every command registers the plugins before it reads its input; a bad input is
    refused within seconds only if registering imports no torch, MuJoCo, placo or
    OpenCV (the configurations live apart from the implementations)."""
    code = (
        "import sys\n"
        "from retarget_framework.plugins import register_configs\n"
        "register_configs()\n"
        "heavy = [m for m in ('torch', 'mujoco', 'placo', 'pinocchio', 'cv2', 'mediapipe')"
        " if m in sys.modules]\n"
        "print(','.join(heavy))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert done.stdout.strip() == "", f"registering the plugins imported {done.stdout.strip()}"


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
    assert cfg.robot._target_.endswith("UrdfRobot") and cfg.robot.description.endswith("s01.yaml")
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


YAML_ROBOT_DIST = Path(__file__).parent / "fixtures" / "yaml_robot_dist"


@pytest.mark.slow
def test_a_yaml_only_robot_package_installs_checks_and_retargets(tmp_path: Path) -> None:
    """A third party's robot as a YAML file and a URDF in a package, registered by one
    entry point: listed with its distribution, passes the check, and retargets the demo
    exactly as the Haier S01 it describes."""
    pip = [sys.executable, "-m", "pip"]
    subprocess.run(
        [*pip, "install", "-q", "--no-deps", "--no-build-isolation", str(YAML_ROBOT_DIST)],
        check=True,
    )

    def python(*code_and_args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-c", *code_and_args], capture_output=True, text=True
        )

    try:
        listing = python("from retarget_framework.cli import plugins_main; plugins_main()")
        row = next(line for line in listing.stdout.splitlines() if " yaml_s01 " in line)
        assert "retarget-yaml-robot" in row and "YAML-only" in row, row
        check = python(
            "import sys; from retarget_framework.cli import plugins_main; "
            "sys.argv = ['retarget-plugins', 'check', 'yaml_s01', '--solver', 'batched', "
            "'--frames', '8']; plugins_main()"
        )
        assert check.returncode == 0, check.stdout + check.stderr
        assert "all checks passed" in check.stdout
        q = {}
        for robot in ("yaml_s01", "haier_s01"):
            run = python(
                "from retarget_framework.cli import main; main()",
                f"+robot={robot}",
                "+solver=batched",
                "observer.sequence=thank_you",
                f"output.dir={tmp_path / robot}",
                "progress=false",
            )
            assert run.returncode == 0, run.stderr
            q[robot] = np.load(tmp_path / robot / "thank_you" / "trajectory.npz")["q"]
        np.testing.assert_array_equal(q["yaml_s01"], q["haier_s01"])
    finally:
        subprocess.run([*pip, "uninstall", "-q", "-y", "retarget-yaml-robot"], check=True)


BROKEN_DIST = "retarget-broken-plugin"
BROKEN_ENTRY_POINT = "broken_robot"
BROKEN_MODULE = "retarget_broken_plugin"
FAST_RUN = ["observer.sequence=good", *QUICK_STAGES]
_REGISTER = """
from dataclasses import dataclass
from retarget_framework.plugins import ConfigEntry, hookimpl

@dataclass{decorator}
class BrokenRobotConfig:
    _target_: str = "retarget_framework.robot_yaml.UrdfRobot"

@hookimpl
def {hook}():
    {body}
"""
# What a broken plugin's module holds, and the cause retarget-plugins shows for it.
BROKEN_MODULES = {
    "import raises": ("1/0", "ZeroDivisionError: division by zero"),
    "hook raises": (
        _REGISTER.format(
            decorator="",
            hook="retarget_framework_register",
            body='raise RuntimeError("no licence server")',
        ),
        "RuntimeError: no licence server",
    ),
    "hook returns a dict": (
        _REGISTER.format(
            decorator="",
            hook="retarget_framework_register",
            body='return {"robot": BrokenRobotConfig}',
        ),
        "PluginError: retarget_framework_register must return a list of ConfigEntry, got dict",
    ),
    "misspelt hook": (
        _REGISTER.format(decorator="", hook="retarget_framework_regster", body="return []"),
        "PluginError: implements a hook that does not exist",
    ),
    "frozen config": (
        _REGISTER.format(
            decorator="(frozen=True)",
            hook="retarget_framework_register",
            body='return [ConfigEntry("robot", "broken_robot", BrokenRobotConfig, "")]',
        ),
        "PluginError: config entry robot/broken_robot: BrokenRobotConfig is frozen",
    ),
}


def _broken_distribution(root: Path, module_source: str = "1/0") -> Path:
    """A distribution named BROKEN_DIST under ``root`` whose entry point's module holds
    ``module_source``; returns ``root`` (the directory to put on ``sys.path``)."""
    info = root / f"{BROKEN_MODULE}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {BROKEN_DIST}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        f"[{hookspecs.PROJECT}]\n{BROKEN_ENTRY_POINT} = {BROKEN_MODULE}\n"
    )
    (root / f"{BROKEN_MODULE}.py").write_text(textwrap.dedent(module_source))
    return root


@pytest.fixture
def fresh_plugins() -> Iterator[None]:
    """Plugins loaded anew in this test, and again for the tests after it."""

    def clear() -> None:
        forget_plugins()
        sys.modules.pop(BROKEN_MODULE, None)
        importlib.invalidate_caches()

    clear()
    yield
    clear()


@pytest.mark.parametrize("case", list(BROKEN_MODULES))
def test_a_broken_plugin_is_set_aside_and_the_others_load(
    case: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fresh_plugins: None
) -> None:
    source, cause = BROKEN_MODULES[case]
    monkeypatch.syspath_prepend(str(_broken_distribution(tmp_path, source)))
    (broken,) = broken_plugins()
    assert (broken.distribution, broken.entry_point, broken.target) == (
        BROKEN_DIST,
        BROKEN_ENTRY_POINT,
        BROKEN_MODULE,
    )
    assert broken.cause.startswith(cause), broken.cause
    assert "\n" not in broken.cause
    assert not plugin_manager().has_plugin(BROKEN_ENTRY_POINT)
    assert {"haier_s01", "pinocchio", "placo"} <= set(options("robot") + options("solver"))
    assert "broken_robot" not in options("robot")


def _with_broken_plugin(tmp_path: Path) -> dict[str, str]:
    """The environment of a command line that finds the broken distribution installed."""
    root = str(_broken_distribution(tmp_path / "site"))
    path = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)
    return {**os.environ, "PYTHONPATH": path}


def _run(args: list[str], env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(args, capture_output=True, text=True, env=env, timeout=600)


CAUSE_LINE = (
    f"plugin {BROKEN_ENTRY_POINT!r} ({BROKEN_MODULE}) of distribution {BROKEN_DIST!r} "
    "failed to load: ZeroDivisionError: division by zero"
)


def test_retarget_plugins_lists_a_broken_plugin_and_check_fails(tmp_path: Path) -> None:
    """Before: both exited 2 with 'loading a 'retarget_framework' entry point failed:
    division by zero', naming neither the plugin nor its distribution."""
    env = _with_broken_plugin(tmp_path)
    listing = _run(PLUGINS, env)
    assert listing.returncode == 0, listing.stderr
    lines = listing.stdout.splitlines()
    assert any(line.split()[:3] == ["robot", "haier_s01", "retarget-framework"] for line in lines)
    start = lines.index("broken (failed to load; runs go on without them: fix or uninstall each):")
    assert lines[start + 1].split() == ["distribution", "entry", "point", "target", "cause"]
    row = [BROKEN_DIST, BROKEN_ENTRY_POINT, BROKEN_MODULE, "ZeroDivisionError: division by zero"]
    assert lines[start + 2].split(maxsplit=3) == row
    check = _run([*PLUGINS, "check", "haier_s01", "--solver", "batched", "--frames", "2"], env)
    assert check.returncode == 1, check.stdout + check.stderr
    assert f"FAIL  plugins: {CAUSE_LINE}; fix or uninstall {BROKEN_DIST!r}" in check.stdout


def test_a_run_goes_on_beside_a_broken_plugin_and_one_that_selects_it_fails(
    tmp_path: Path,
) -> None:
    """The issue's acceptance: with a deliberately broken plugin installed,
    ``retarget +robot=haier_s01 +solver=placo`` completes (with one warning line); asking
    for an option the broken plugin may provide fails with the usual list of valid ones
    and names it."""
    env = _with_broken_plugin(tmp_path)
    out = tmp_path / "run"
    run = _run(
        [*RETARGET, "+robot=haier_s01", "+solver=placo", *FAST_RUN, f"output.dir={out}"], env
    )
    assert run.returncode == 0, run.stderr
    assert (out / "good" / "trajectory.npz").is_file()
    (warning,) = [line for line in run.stderr.splitlines() if line.strip()]
    assert warning.startswith(f"warning: {CAUSE_LINE}; running without it"), warning
    selected = _run([*RETARGET, f"+robot={BROKEN_ENTRY_POINT}", "+solver=placo"], env)
    assert selected.returncode == 2
    assert f"unknown robot {BROKEN_ENTRY_POINT!r}; installed robots: " in selected.stderr
    assert "'haier_s01'" in selected.stderr and CAUSE_LINE in selected.stderr
    assert "warning:" not in selected.stderr  # named once, in the error


def _robot_file_distribution(root: Path, name: str, with_file: bool) -> Path:
    """A distribution registering package ``<name>_pkg``'s ``<name>.yaml`` as a robot
    (entry-point group retarget_framework.robots), the Haier S01's file copied in."""
    from retarget_plugins.robots.haier_s01 import ROBOT_FILE, URDF_PATH

    info = root / f"{name}_pkg-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}-dist\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[retarget_framework.robots]\n{name} = {name}_pkg\n")
    package = root / f"{name}_pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    if with_file:
        (package / f"{name}.yaml").write_text(ROBOT_FILE.read_text())
        (package / URDF_PATH.name).write_text(URDF_PATH.read_text())
    return root


def test_robot_files_register_and_a_missing_one_is_a_broken_plugin(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fresh_plugins: None
) -> None:
    monkeypatch.syspath_prepend(str(_robot_file_distribution(tmp_path / "a", "lab_arms", True)))
    monkeypatch.syspath_prepend(str(_robot_file_distribution(tmp_path / "b", "no_file", False)))
    try:
        (reg,) = [r for r in registered_entries() if r.entry.name == "lab_arms"]
        assert (reg.entry.group, reg.distribution) == ("robot", "lab_arms-dist")
        assert reg.entry.description.startswith("Haier S01")  # the file's summary
        (broken,) = broken_plugins()
        assert (broken.distribution, broken.entry_point) == ("no_file-dist", "no_file")
        assert "holds no no_file.yaml" in broken.cause
        assert "no_file" not in options("robot")
    finally:
        for name in ("lab_arms_pkg", "no_file_pkg"):
            sys.modules.pop(name, None)


def test_one_installation_seen_twice_registers_its_robot_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fresh_plugins: None
) -> None:
    """An editable install's metadata and the source tree's egg-info both on sys.path list
    one distribution twice: its robot file registers once. Two distributions that register
    one name remain an error."""
    monkeypatch.syspath_prepend(str(_robot_file_distribution(tmp_path / "a", "twice", True)))
    monkeypatch.syspath_prepend(str(_robot_file_distribution(tmp_path / "b", "twice", True)))
    try:
        assert options("robot").count("twice") == 1
        other = _robot_file_distribution(tmp_path / "c", "twice", True)
        info = next(other.glob("*.dist-info"))
        (info / "METADATA").write_text("Metadata-Version: 2.1\nName: other-dist\nVersion: 0.1\n")
        monkeypatch.syspath_prepend(str(other))
        forget_plugins()
        with pytest.raises(PluginError, match="robot/twice is registered by both"):
            registered_entries()
    finally:
        sys.modules.pop("twice_pkg", None)
