"""The one plugin manager: entry points of group ``retarget_framework`` -> Hydra ConfigStore.

Built-in stages are ordinary plugins registered through this project's own entry points.
Nothing is loaded at import time; :func:`plugin_manager` builds the manager on first use.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import pluggy

from retarget_framework.errors import PluginError
from retarget_framework.plugins import hookspecs
from retarget_framework.plugins.entry import ConfigEntry


@dataclass(frozen=True)
class RegisteredEntry:
    """A config entry with the plugin and distribution that provided it."""

    entry: ConfigEntry
    plugin: str
    distribution: str


@functools.cache
def plugin_manager() -> pluggy.PluginManager:
    """Build the manager, load every installed entry point and validate implementations."""
    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    try:
        pm.load_setuptools_entrypoints(hookspecs.PROJECT)
    except Exception as exc:  # a broken third-party package must not hide which one it was
        raise PluginError(f"loading a '{hookspecs.PROJECT}' entry point failed: {exc}") from exc
    try:
        pm.check_pending()
    except pluggy.PluginValidationError as exc:
        raise PluginError(
            f"a plugin implements a hook that does not exist: {exc}. Valid hooks: "
            + ", ".join(n for n in dir(pm.hook) if n.startswith(hookspecs.PROJECT))
        ) from exc
    return pm


def _distributions(pm: pluggy.PluginManager) -> dict[int, str]:
    return {id(plugin): dist.project_name for plugin, dist in pm.list_plugin_distinfo()}


@functools.cache
def registered_entries() -> tuple[RegisteredEntry, ...]:
    """Every entry of every installed plugin; duplicates (same group and name) are an error."""
    pm = plugin_manager()
    dists = _distributions(pm)
    seen: dict[tuple[str, str], RegisteredEntry] = {}
    for impl in pm.hook.retarget_framework_register.get_hookimpls():
        plugin_name = impl.plugin_name
        entries = impl.function()
        if not isinstance(entries, list | tuple):
            raise PluginError(
                f"plugin {plugin_name!r}: retarget_framework_register must return a list of "
                f"ConfigEntry, got {type(entries).__name__}"
            )
        for entry in entries:
            if not isinstance(entry, ConfigEntry):
                raise PluginError(
                    f"plugin {plugin_name!r} registered {entry!r}; expected ConfigEntry"
                )
            reg = RegisteredEntry(entry, plugin_name, dists.get(id(impl.plugin), "(unknown)"))
            key = (entry.group, entry.name)
            if key in seen:
                raise PluginError(
                    f"{entry.group}/{entry.name} is registered by both {seen[key].plugin!r} "
                    f"and {plugin_name!r}; uninstall one of them"
                )
            seen[key] = reg
    return tuple(sorted(seen.values(), key=lambda r: (r.entry.group, r.entry.name)))


def options(group: str) -> list[str]:
    """Names registered in one config group."""
    return [r.entry.name for r in registered_entries() if r.entry.group == group]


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
        cs.store(group=e.group, name=f"base_{e.name}", node=e.node, provider=reg.plugin)
        if not _has_yaml_preset(e.group, e.name):
            cs.store(group=e.group, name=e.name, node=e.node, provider=reg.plugin)


def _has_yaml_preset(group: str, name: str) -> bool:
    """True when ``conf/<group>/<name>.yaml`` exists: the preset extends ``base_<name>``
    and must not be shadowed by (or merged with) a ConfigStore node of the same name."""
    from importlib.resources import files

    return files("retarget_conf").joinpath(group, f"{name}.yaml").is_file()
