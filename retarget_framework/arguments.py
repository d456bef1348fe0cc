"""The ``retarget`` command line before Hydra sees it: ``--help``, and the checks that
refuse a bad command line with one line naming what is wrong and what is valid (a split
path, a missing input, a missing or unknown robot or solver, an unknown appended key or
override, every value of a sweep), each before any plugin is imported or any directory
is created where it can be.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from retarget_framework.api import build_stage, compose_config, instantiate_observer
from retarget_framework.conditioning import parse_conditioning
from retarget_framework.errors import ConfigError, RetargetError, choices
from retarget_framework.stages.table import STAGES

REQUIRED_GROUPS = ("robot", "solver")
_GROUP_ARG = re.compile(r"^\+{0,2}(?P<group>[a-z_]+)=(?P<value>[^\s]*)$")


def _selected(argv: list[str], group: str) -> list[str] | None:
    """Options a command line selects for ``group`` (comma sweeps split), or None."""
    for arg in argv:
        m = _GROUP_ARG.match(arg)
        if m and m.group("group") == group:
            value = m.group("value")
            if value.startswith(("choice(", "range(", "glob(")):
                return []  # a sweep function: let Hydra resolve it
            return [v for v in value.split(",") if v]
    return None


# Hydra's flags whose next word is their value, not an override.
HELP_EXAMPLES = (
    ("the main job, on the built-in demo", "retarget +robot=haier_s01 +solver=placo"),
    ("a video", "retarget +robot=haier_s01 +solver=batched observer=video observer.path=clip.mp4"),
    (
        "keypoint files (.pose)",
        "retarget +robot=haier_s01 +solver=batched observer=pose_file observer.path=DIR",
    ),
    ("an option", "retarget +robot=haier_s01 +solver=placo solver.candidates=4 filter=none"),
    (
        "a paper ablation, then its tables",
        "retarget -m +robot=haier_s01 +solver=placo +experiment=ablation_palm "
        "hydra/launcher=joblib hydra.sweep.dir=sweeps/palm && retarget-report sweeps/palm",
    ),
    ("a path with spaces", '"observer.path=my clip.mp4" (one shell word)'),
)


def _experiments() -> list[str]:
    """The experiment presets (``conf/experiment/*.yaml``)."""
    from importlib.resources import files

    try:
        folder = files("retarget_conf").joinpath("experiment")
        return sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml"))
    except (OSError, ModuleNotFoundError):
        return []


def product_help() -> str:
    """``retarget --help``: the product's groups with their installed options (the default
    marked), how options are set, and examples. Hydra's generic page listed its internal
    ``base_*`` schema entries and "cli is powered by Hydra"; it stays at ``--hydra-help``."""
    from omegaconf import OmegaConf

    from retarget_framework.plugins import GROUPS, options

    defaults: dict[str, set[str]] = {}  # group -> its options in the primary defaults list
    try:
        from importlib.resources import files

        primary = OmegaConf.to_container(
            OmegaConf.create(files("retarget_conf").joinpath("config.yaml").read_text())
        )
        entries = primary.get("defaults", []) if isinstance(primary, dict) else []
        for entry in entries:
            if isinstance(entry, dict):
                for key, value in entry.items():
                    defaults.setdefault(str(key).split("@")[0], set()).add(str(value))
    except (OSError, ValueError, ModuleNotFoundError):
        defaults = {}
    width = max(len(g) for g in GROUPS)
    lines = [
        "retarget: a monocular video of a person -> joint commands for a dual-arm robot",
        "",
        "usage: retarget +robot=<robot> +solver=<solver> [group=option ...] [key=value ...]",
        "       retarget -m ... (a sweep: comma-separated values)  |  retarget-plugins  |  "
        "retarget-report <sweep dir>",
        "",
        "groups and their installed options ([x] = the default; + appends robot and solver):",
    ]
    for group in GROUPS:
        chosen = defaults.get(group, set())
        names = [f"[{n}]" if n in chosen else n for n in options(group)]
        required = " (required: +" + group + "=...)" if group in REQUIRED_GROUPS else ""
        lines.append(f"  {group:<{width}}  {', '.join(names)}{required}")
    lines.append(f"  {'experiment':<{width}}  {', '.join(_experiments())} (+experiment=...)")
    lines += [
        "",
        "options: every field of a chosen group, as group.field=value (solver.candidates=4,",
        "  reconstruction.weights.temporal=0.5); `--cfg job` prints the composed configuration",
        "  with every field and its value; the README documents each group.",
        "",
        "examples:",
        *(f"  {what}:\n    {command}" for what, command in HELP_EXAMPLES),
        "",
        "Hydra's own flags and help: retarget --hydra-help",
    ]
    return "\n".join(lines)


HYDRA_FLAGS_WITH_VALUE = (
    "--config-dir", "-cd", "--config-path", "-cp", "--config-name", "-cn", "--cfg", "-c",
    "--package", "-p", "--info", "-i", "--experimental-rerun",
)  # fmt: skip


def check_bare_words(argv: list[str]) -> None:
    """A word without ``=`` among the overrides is usually the rest of a path with spaces
    that the shell split (Hydra said "mismatched input ... expecting ID" and nothing about
    quoting); name it and show the quoting."""
    for i, arg in enumerate(argv):
        if arg.startswith(("-", "~")) or "=" in arg:
            continue  # flags, deletions (~sinks.plots) and overrides
        if i > 0 and argv[i - 1] in HYDRA_FLAGS_WITH_VALUE:
            continue
        before = argv[i - 1] if i > 0 and "=" in argv[i - 1] else None
        example = f'"{before} {arg}"' if before else '"observer.path=my clip.mp4"'
        raise ConfigError(
            f"{arg!r} is not an override (key=value): a value with spaces must be one shell "
            f"word, e.g. {example}"
        )


INPUT_PATH_OPTION = "observer.path"  # every file-reading observer's input (DESIGN.md)


def check_input_path(argv: list[str]) -> None:
    """A missing or empty ``observer.path`` is refused before any plugin is imported
    (registration imports torch, MuJoCo and Pinocchio, which takes seconds:
    ``benchmarks/refusal.py``); the observer's own reader checks everything else (format,
    content, devices and FIFOs). Sweeps (``-m`` with a comma list) are left to the
    observers.
    """
    from retarget_framework.errors import InputError

    for arg in argv:
        key, sep, value = arg.lstrip("+").partition("=")
        if not sep or key != INPUT_PATH_OPTION or not value:
            continue
        if ("-m" in argv or "--multirun" in argv) and "," in value:
            continue
        path = Path(value.strip("'\"")).expanduser()
        if not path.exists() and not path.is_symlink():
            raise InputError(f"{INPUT_PATH_OPTION}={value!r}: no such file or directory")
        if path.is_file() and path.stat().st_size == 0:
            raise InputError(
                f"{INPUT_PATH_OPTION}={value!r}: the file is empty (0 bytes); nothing to read"
            )


def check_arguments(argv: list[str]) -> None:
    """Fail early, listing what is installed, when robot/solver are missing or unknown
    (and which installed plugins failed to load: the option may be theirs)."""
    from retarget_framework.plugins import GROUPS, broken_note, options

    if any(a in ("--help", "-h", "--info", "--cfg", "-c", "--hydra-help") for a in argv):
        return
    missing = [g for g in REQUIRED_GROUPS if _selected(argv, g) is None]
    if missing:
        lines = [f"retarget needs {' and '.join('+' + g + '=<name>' for g in missing)}."]
        for group in REQUIRED_GROUPS:
            lines.append(f"  installed {group}s: {choices(options(group))}")
        if note := broken_note():
            lines.append(f"  note: {note}")
        lines.append("example: retarget +robot=haier_s01 +solver=placo")
        raise ConfigError("\n".join(lines))
    for group in GROUPS:
        chosen = _selected(argv, group)
        if not chosen:
            continue
        valid = options(group)
        for name in chosen:
            if name not in valid and not Path(name).suffix:
                plural = group if group.endswith("s") else f"{group}s"
                message = f"unknown {group} {name!r}; installed {plural}: {choices(valid)}"
                if note := broken_note():
                    message += f"; {note}"
                raise ConfigError(message)


def warn_broken_plugins() -> None:
    """One line on stderr per installed plugin that failed to load: a run that does not
    need it goes on, but its user should know the package is broken and how to act."""
    from retarget_framework.plugins import broken_plugins

    for broken in broken_plugins():
        print(
            f"warning: {broken.describe()}; running without it (fix or uninstall "
            f"{broken.distribution!r}; 'retarget-plugins' lists it)",
            file=sys.stderr,
        )


_APPENDED = re.compile(r"^\+(?!\+)(?P<key>[^=~]+)=")


def check_appended(argv: list[str]) -> None:
    """Refuse an appended key (``+key=value``) that is neither a config group nor under an
    existing section, naming the closest valid ones: Hydra appends any unknown key to the
    config silently, so ``+solvr=placo`` ran without the intended solver. Sweeps too: the
    key is checked, not its values. ``++key`` (force-add) is left alone on purpose.
    """
    import difflib

    appended = [m.group("key").strip() for a in argv if (m := _APPENDED.match(a))]
    appended = [k for k in appended if not k.startswith(("hydra.", "hydra/"))]
    if not appended:
        return
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    with initialize_config_module(config_module="retarget_conf", version_base="1.3"):
        groups = sorted(
            g for g in GlobalHydra.instance().config_loader().list_groups("") if g != "hydra"
        )
        try:
            cfg = compose("config")
        except (HydraException, OmegaConfBaseException):
            cfg = None
    for key in appended:
        if "@" in key and key.split("@", 1)[0].split("/", 1)[0] in groups:
            continue  # a group's option placed at another package: +observer@observer.sources.x
        head, _, rest = key.replace("/", ".").partition(".")
        sections = sorted(set(groups) | ({str(k) for k in cfg} if cfg is not None else set()))
        if not rest and head in groups:
            continue
        if rest and cfg is not None and OmegaConf.select(cfg, key.rpartition(".")[0]) is not None:
            continue
        if rest and head in groups:
            continue  # a field of a group chosen on the same command line: composed later
        close = difflib.get_close_matches(head, sections, n=3, cutoff=0.6)
        hint = f" (did you mean {' or '.join('+' + c for c in close)}?)" if close else ""
        raise ConfigError(
            f"+{key}: {head!r} is not a config group or option{hint}; config groups: "
            f"{choices(groups)} (`+` appends a group's choice, e.g. +solver=placo; set an "
            "existing option without it, e.g. solver.candidates=4)"
        )


def check_overrides(argv: list[str]) -> None:
    """Compose the config once before Hydra runs, so a misspelt option or a wrong type
    fails with the option's path and the valid options of its node.

    Sweeps (``-m``) are checked value by value (:func:`check_sweep`).
    """
    if any(a in ("-m", "--multirun") for a in argv):
        check_sweep(argv)
        return
    if any(a.startswith("-") for a in argv):
        return
    compose_config([a for a in argv if not _is_hydra_override(a)])


def _is_hydra_override(arg: str) -> bool:
    return arg.lstrip("+~").startswith(("hydra.", "hydra/"))


# Top-level keys of a swept option whose node is not a stage to build (or is built by
# the job anyway at no risk): a sweep over them is checked by composition alone; so are
# the groups of named instances (sinks, metrics: the stage table's "many").
_UNBUILT_SWEEP_HEADS = frozenset({"experiment", "output", "seed", "progress", "verbose"})
_MANY_KEYS = frozenset(s.config_key for s in STAGES if s.cardinality == "many")


def check_sweep(argv: list[str]) -> None:
    """Every value of every swept option (``key=a,b``, ``range(...)``, ``choice(...)``)
    composed, and its stage built, before Hydra creates the sweep directory: a typo in
    the last value fails now, naming it, not after the jobs before it have run (and
    without a ``multirun.yaml`` left behind). Each value is tried with the other swept
    options at their first value; the stage's constructor checks the value's range.
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    overrides = [a for a in argv if not a.startswith("-") and not _is_hydra_override(a)]
    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except HydraException as exc:
        raise ConfigError(f"invalid override: {exc}") from exc
    fixed: list[str] = []
    swept: list[tuple[str, list[str]]] = []
    for text, override in zip(overrides, parsed, strict=True):
        if override.is_sweep_override():
            prefix = text[: len(text) - len(text.lstrip("+~"))]
            key = prefix + override.get_key_element()
            swept.append((key, [str(v) for v in override.sweep_string_iterator()]))
        else:
            fixed.append(text)
    # The fixed options once (a sweep's misspelt fixed option fails here too), then each
    # swept value.
    compose_config([*fixed, *(f"{k}={v[0]}" for k, v in swept if v)])
    for i, (key, values) in enumerate(swept):
        others = [f"{k}={v[0]}" for j, (k, v) in enumerate(swept) if j != i and v]
        for value in values:
            cfg = compose_config([*fixed, *others, f"{key}={value}"])
            head = key.lstrip("+~").split("@", 1)[0].replace("/", ".").split(".", 1)[0]
            if head in _UNBUILT_SWEEP_HEADS or head in _MANY_KEYS or cfg.get(head) is None:
                continue
            try:
                if head == "conditioning":
                    parse_conditioning(cfg.conditioning)
                elif head == "observer":
                    instantiate_observer(cfg.observer, int(cfg.get("seed", 0)))
                else:
                    build_stage(cfg[head], head)
            except RetargetError as exc:
                raise type(exc)(f"sweep value {key}={value}: {exc}") from exc
