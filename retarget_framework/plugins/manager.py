"""The one plugin manager: entry points of group ``retarget_framework`` -> Hydra ConfigStore.

Built-in stages are ordinary plugins registered through this project's own entry points.
Nothing is loaded at import time; :func:`plugin_manager` builds the manager on first use.

Each installed entry point is loaded, validated and asked for its config entries on its
own. One that fails (its module raises at import, it implements a hook that does not
exist, its registration hook raises or returns something else than config entries) is
set aside as a :class:`BrokenPlugin`, named with its distribution, and everything else
loads: one broken third-party package must not stop every run. pluggy's own
``load_setuptools_entrypoints`` stops at the first failure with the bare exception
(``division by zero``), which names neither the plugin nor its package; this loader does
what it does (every distribution's entry points in the group, first of a name wins) with
each step isolated.
"""

from __future__ import annotations

import functools
import importlib.metadata
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pluggy

import retarget_framework.plugins.hookspecs as hookspecs
from retarget_framework.errors import PluginError, choices
from retarget_framework.plugins.entry import ConfigEntry

# Entry points of packages that ship robots as data: ``my_robot = "my_robot_package"``
# registers the package's ``my_robot.yaml`` (:mod:`retarget_framework.robot_yaml`).
ROBOT_FILES = "retarget_framework.robots"


def robot_file_entry(ep: importlib.metadata.EntryPoint) -> ConfigEntry:
    """``+robot=<ep.name>``: the robot file ``<ep.name>.yaml`` of package ``ep.value``, as the
    generic :class:`~retarget_framework.robot_yaml.UrdfRobotConfig` with that file as its
    ``description`` (overrides of single keys still work: ``robot.reference.<joint>=``)."""
    import dataclasses
    from importlib.resources import files

    from retarget_framework.robot_yaml import UrdfRobotConfig, load_yaml

    path = Path(str(files(ep.value).joinpath(f"{ep.name}.yaml")))
    if not path.is_file():
        raise PluginError(
            f"{ROBOT_FILES} entry point {ep.name} = {ep.value!r}: the package holds no "
            f"{ep.name}.yaml (a robot file is named after its entry point)"
        )
    summary = str(load_yaml(path).get("summary") or f"a robot described by {path.name}")
    node = dataclasses.make_dataclass(
        "".join(part.title() for part in ep.name.split("_")) + "Config",
        [("description", str | None, dataclasses.field(default=str(path)))],
        bases=(UrdfRobotConfig,),
        namespace={"__module__": UrdfRobotConfig.__module__, "__doc__": summary},
    )
    return ConfigEntry("robot", ep.name, node, summary)


@dataclass(frozen=True)
class RegisteredEntry:
    """A config entry with the plugin and distribution that provided it."""

    entry: ConfigEntry
    plugin: str
    distribution: str


@dataclass(frozen=True)
class BrokenPlugin:
    """An installed entry point that failed to load or register; runs go on without it.

    Attributes:
        distribution: the package that declares it (what to fix or uninstall).
        entry_point: its name in the ``retarget_framework`` group.
        target: what it points at (``module`` or ``module:attribute``).
        cause: one line: the exception's type and message.
    """

    distribution: str
    entry_point: str
    target: str
    cause: str

    def describe(self) -> str:
        return (
            f"plugin {self.entry_point!r} ({self.target}) of distribution "
            f"{self.distribution!r} failed to load: {self.cause}"
        )


@dataclass(frozen=True)
class _Plugins:
    manager: pluggy.PluginManager
    entries: tuple[RegisteredEntry, ...]  # of the plugins that loaded, in loading order
    broken: tuple[BrokenPlugin, ...]


def _one_line(exc: BaseException) -> str:
    """``Type: message`` on one line (the first line of a long message)."""
    message = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {message[0]}" if message else type(exc).__name__


@functools.cache
def _plugins() -> _Plugins:
    """Load every entry point of the group, each on its own (see the module docstring)."""
    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    entries: list[RegisteredEntry] = []
    broken: list[BrokenPlugin] = []
    robot_files: set[tuple[str, str]] = set()
    for dist in list(importlib.metadata.distributions()):
        distribution = dist.metadata["Name"] or "(unknown)"
        for ep in dist.entry_points:
            if ep.group == ROBOT_FILES:  # a package shipping <name>.yaml beside a URDF
                # One installation can be listed twice (an editable install's metadata and
                # the source tree's egg-info on sys.path); two distributions registering one
                # name stay an error (registered_entries).
                if (distribution, ep.name) in robot_files:
                    continue
                robot_files.add((distribution, ep.name))
                try:
                    entries.append(RegisteredEntry(robot_file_entry(ep), ep.name, distribution))
                except Exception as exc:
                    broken.append(BrokenPlugin(distribution, ep.name, ep.value, _one_line(exc)))
                continue
            if ep.group != hookspecs.PROJECT or pm.has_plugin(ep.name):
                continue
            try:
                entries.extend(_load(pm, ep, distribution))
            except Exception as exc:  # whatever a third party's import or hook raises
                if pm.has_plugin(ep.name):
                    pm.unregister(name=ep.name)
                broken.append(BrokenPlugin(distribution, ep.name, ep.value, _one_line(exc)))
    return _Plugins(pm, tuple(entries), tuple(broken))


def _load(
    pm: pluggy.PluginManager, ep: importlib.metadata.EntryPoint, distribution: str
) -> list[RegisteredEntry]:
    """Import, register and validate one entry point; return its config entries."""
    plugin = ep.load()
    pm.register(plugin, name=ep.name)
    try:
        pm.check_pending()
    except pluggy.PluginValidationError as exc:
        hooks = [n for n in dir(pm.hook) if n.startswith(hookspecs.PROJECT)]
        raise PluginError(
            f"implements a hook that does not exist ({exc}); valid hooks: {choices(hooks)}"
        ) from exc
    found: list[RegisteredEntry] = []
    for impl in pm.hook.retarget_framework_register.get_hookimpls():
        if impl.plugin is plugin:
            found.extend(RegisteredEntry(e, ep.name, distribution) for e in _entries_of(impl))
    return found


def _entries_of(impl: Any) -> list[ConfigEntry]:
    """The config entries one registration hook returns, checked."""
    entries = impl.function()
    if not isinstance(entries, list | tuple):
        raise PluginError(
            "retarget_framework_register must return a list of ConfigEntry, got "
            f"{type(entries).__name__}"
        )
    for entry in entries:
        if not isinstance(entry, ConfigEntry):
            raise PluginError(f"registered {entry!r}; expected ConfigEntry")
    return list(entries)


def plugin_manager() -> pluggy.PluginManager:
    """The manager, with every installed plugin that loaded and validated registered."""
    return _plugins().manager


def broken_plugins() -> tuple[BrokenPlugin, ...]:
    """The installed entry points that failed to load or register, with their causes."""
    return _plugins().broken


@functools.cache
def registered_entries() -> tuple[RegisteredEntry, ...]:
    """Every entry of every plugin that loaded; duplicates (same group and name) are an
    error: which of the two a run selected would depend on the order of ``sys.path``."""
    seen: dict[tuple[str, str], RegisteredEntry] = {}
    for reg in _plugins().entries:
        key = (reg.entry.group, reg.entry.name)
        if key in seen:
            raise PluginError(
                f"{reg.entry.group}/{reg.entry.name} is registered by both "
                f"{seen[key].plugin!r} ({seen[key].distribution}) and {reg.plugin!r} "
                f"({reg.distribution}); uninstall one of them"
            )
        seen[key] = reg
    return tuple(sorted(seen.values(), key=lambda r: (r.entry.group, r.entry.name)))


def forget_plugins() -> None:
    """Forget what was loaded: the next use loads the installed entry points anew (for a
    process in which ``sys.path`` or the installed distributions changed)."""
    _plugins.cache_clear()
    registered_entries.cache_clear()


def options(group: str) -> list[str]:
    """Names registered in one config group."""
    return [r.entry.name for r in registered_entries() if r.entry.group == group]


def complete_options(group: str) -> list[str]:
    """The options of a group that build with no further setting: not those with a
    required field (``robot=urdf`` needs ``robot.description=<file>``). What "every
    installed robot" means to a check or a benchmark."""
    import dataclasses

    from omegaconf import MISSING

    def complete(node: type[Any]) -> bool:
        return all(f.default is not MISSING for f in dataclasses.fields(node))

    return [
        r.entry.name
        for r in registered_entries()
        if r.entry.group == group and complete(r.entry.node)
    ]


def broken_note() -> str:
    """For a message about an option that is not installed: the plugins that failed to
    load, which may be the ones providing it ("" when every plugin loaded)."""
    broken = broken_plugins()
    if not broken:
        return ""
    return (
        f"{len(broken)} installed plugin(s) failed to load, and their options are missing: "
        + "; ".join(b.describe() for b in broken)
        + " (fix or uninstall it; 'retarget-plugins' lists it)"
    )


@functools.cache
def register_configs() -> None:
    """Store every plugin entry in Hydra's ConfigStore (once per process).

    Each entry is stored as ``<group>/base_<name>`` for YAML presets that extend it, and as
    ``<group>/<name>`` (selectable directly, so a third-party plugin needs no YAML) unless
    this project's ``conf/`` ships a preset of that name.
    """
    from hydra.core.config_store import ConfigStore

    from retarget_framework.config import register_schemas

    register_schemas()
    cs = ConfigStore.instance()
    for reg in registered_entries():
        e = reg.entry
        node = _with_common_options(e.group, e.node)
        cs.store(group=e.group, name=f"base_{e.name}", node=node, provider=reg.plugin)
        if not _has_yaml_preset(e.group, e.name):
            cs.store(group=e.group, name=e.name, node=node, provider=reg.plugin)


def _with_common_options(group: str, node: type[Any]) -> Any:
    """The entry's node, with the options the framework gives every option of its group
    (a plugin need not declare them): ``observer.noise_px`` (a seeded perturbation of the
    2D keypoints, :class:`~retarget_framework.observations.NoisyObserver`)."""
    if group != "observer":
        return node
    import dataclasses

    from retarget_framework.observations import NOISE_OPTION

    if NOISE_OPTION in {f.name for f in dataclasses.fields(node)}:
        return node
    # A subclass with the option added: still a structured config (Hydra composes it at
    # any package, e.g. the multi observer's sources; OmegaConf checks its type).
    return dataclasses.make_dataclass(
        node.__name__,
        [(NOISE_OPTION, float, dataclasses.field(default=0.0))],
        bases=(node,),
        namespace={"__module__": node.__module__, "__doc__": node.__doc__},
    )


def _has_yaml_preset(group: str, name: str) -> bool:
    """True when ``conf/<group>/<name>.yaml`` exists: the preset extends ``base_<name>``
    and must not be shadowed by (or merged with) a ConfigStore node of the same name."""
    from importlib.resources import files

    return files("retarget_conf").joinpath(group, f"{name}.yaml").is_file()
