"""Command line: ``retarget`` (a Hydra app) and ``retarget-plugins``."""

from __future__ import annotations

import logging
import re
import sys
from pathlib import Path
from typing import Any

from retarget_framework.api import build_pipeline, build_stage, compose_config, instantiate_observer
from retarget_framework.conditioning import parse_conditioning
from retarget_framework.errors import ConfigError, RetargetError, choices
from retarget_framework.interrupts import stops_quietly
from retarget_framework.pipes import quiet_on_closed_stdout
from retarget_framework.stages.table import STAGES
from retarget_framework.threads import no_blas_thread_pool

log = logging.getLogger("retarget")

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


def run_config(cfg: Any, record: dict[str, str] | None = None) -> dict[str, Any]:
    """Build the pipeline from a composed config and run it (used by the CLI and tests).

    ``record``: files to write into the claimed results directory before any result (the
    CLI's Hydra record, :func:`hydra_record`).
    """
    from retarget_framework import progress
    from retarget_framework.engine import run

    progress.set_enabled(bool(cfg.get("progress", True)))
    pipe, settings = build_pipeline(cfg)
    if cfg.output.dir:
        out = Path(cfg.output.dir)
    else:
        from hydra.core.hydra_config import HydraConfig

        out = Path(HydraConfig.get().runtime.output_dir)
    return run(pipe, out, settings, record)


HYDRA_RECORD_DIR = ".hydra"  # where retarget-report reads a job's overrides and settings


def hydra_record(cfg: Any) -> dict[str, str]:
    """The Hydra record of this job (``.hydra/config.yaml``, ``hydra.yaml``,
    ``overrides.yaml``: the files Hydra itself writes) for the directory the run claims.

    ``conf/config.yaml`` turns Hydra's own copy off (``hydra.output_subdir: null``): Hydra
    writes it into its run directory before the task starts, before the run has claimed
    a directory, so two runs given one name (``hydra.run.dir=``, or a collision of
    default names) would overwrite each other's record, and a run sent to ``<dir>-1``
    would have none. Written by the run into the directory it claimed, the record always
    describes the results beside it.
    """
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    hydra_cfg = HydraConfig.instance().cfg  # {"hydra": ...}, as Hydra writes hydra.yaml
    assert hydra_cfg is not None, "hydra_record needs a running Hydra job"
    return {
        f"{HYDRA_RECORD_DIR}/config.yaml": OmegaConf.to_yaml(cfg),
        f"{HYDRA_RECORD_DIR}/hydra.yaml": OmegaConf.to_yaml(hydra_cfg),
        f"{HYDRA_RECORD_DIR}/overrides.yaml": OmegaConf.to_yaml(HydraConfig.get().overrides.task),
    }


def _log_to_files(level: int, message: str) -> None:
    """``message`` into the run's log files (Hydra's ``cli.log``) only: the console shows an
    error once, as the ``error: ...`` line (it was printed twice, as a log line too)."""
    record = log.makeRecord(log.name, level, __file__, 0, "%s", (message,), None)
    for handler in logging.getLogger().handlers:
        if isinstance(handler, logging.FileHandler):
            handler.handle(record)


# Libraries whose INFO lines reach the console in every run (OpenGL's "No
# OpenGL_accelerate module loaded", matplotlib's font cache, MediaPipe's absl).
QUIET_LIBRARIES = ("OpenGL", "matplotlib", "absl", "PIL", "numba", "h5py", "urllib3", "jax")


def quiet_libraries(verbose: bool) -> None:
    """Third-party loggers at WARNING unless ``verbose`` (``verbose=true`` on the command
    line brings their INFO lines back)."""
    from retarget_framework.native_output import set_quiet

    for name in QUIET_LIBRARIES:
        logging.getLogger(name).setLevel(logging.NOTSET if verbose else logging.WARNING)
    set_quiet(not verbose)  # native libraries' fd-2 chatter (MediaPipe), filtered unless verbose


def _task(cfg: Any) -> None:
    quiet_libraries(bool(cfg.get("verbose", False)))
    from retarget_framework.jit import announce_compilation, kernel_cache_dir, kernel_cache_is_empty

    if kernel_cache_is_empty():
        log.info(
            "first run on this machine: the compiled kernels are built once (about a minute "
            "on 2 cores) and cached in %s; later runs load them",
            kernel_cache_dir(),
        )
        announce_compilation(log.info)
    try:
        summary = run_config(cfg, hydra_record(cfg))
    except RetargetError as exc:
        _log_to_files(logging.ERROR, str(exc))
        print(f"error: {exc}", file=sys.stderr)
        # A usage error (an option's value, a missing option: ConfigError) exits 2 as the
        # checks before Hydra do; input and environment errors exit 1.
        sys.exit(2 if isinstance(exc, ConfigError) else 1)
    for name, metrics in summary["sequences"].items():
        log.info(
            "%s: %d frames, upper arm %.2f°, forearm %.2f°, palm %.2f°, %d limit violations",
            name,
            metrics["frames"],
            metrics["retarget.upper_arm_deg_mean"],
            metrics["retarget.forearm_deg_mean"],
            metrics["retarget.palm_deg_mean"],
            metrics["validation.joint_limit_violations"],
        )
    print(f"results written to {summary['output_dir']}")
    unsafe = summary.get("unsafe") or {}
    for name, problems in unsafe.items():
        for problem in problems:
            print(f"warning: sequence {name}: {problem}", file=sys.stderr)
    if unsafe and summary.get("strict"):
        print(
            f"error: validator.strict=true and {len(unsafe)} sequence(s) are unsafe to send "
            "to the robot as written (listed above)",
            file=sys.stderr,
        )
        sys.exit(3)


def default_gl_backend() -> None:
    """Choose MuJoCo's OpenGL backend before anything imports mujoco (it reads
    ``MUJOCO_GL`` once, at import): software OSMesa on a machine without a display, when
    the library is installed, else EGL. A value the user set is kept."""
    import ctypes.util
    import os

    if "MUJOCO_GL" in os.environ or os.environ.get("DISPLAY"):
        return
    os.environ["MUJOCO_GL"] = "osmesa" if ctypes.util.find_library("OSMesa") else "egl"


@quiet_on_closed_stdout
@stops_quietly("retarget")
def main() -> None:
    """Entry point of ``retarget``."""
    default_gl_backend()
    no_blas_thread_pool()
    import hydra

    from retarget_framework.plugins import register_configs

    if any(a in ("--help", "-h") for a in sys.argv[1:]):
        register_configs()
        print(product_help())
        return
    # Before any plugin is imported: a split path (usage, exit 2), then a missing or
    # empty input (exit 1).
    for check, status in ((check_bare_words, 2), (check_input_path, 1)):
        try:
            check(sys.argv[1:])
        except RetargetError as exc:
            print(f"error: {exc}", file=sys.stderr)
            sys.exit(status)
    try:
        register_configs()
        check_arguments(sys.argv[1:])
        check_appended(sys.argv[1:])
        warn_broken_plugins()  # after the checks: an unknown option's error names them
        check_overrides(sys.argv[1:])
    except RetargetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    app = hydra.main(config_path="pkg://retarget_conf", config_name="config", version_base="1.3")(
        _task
    )
    app()


@quiet_on_closed_stdout
@stops_quietly("retarget-plugins")
def plugins_main(argv: list[str] | None = None) -> None:
    """Entry point of ``retarget-plugins``: list every installed plugin option and every
    plugin that failed to load, or ``retarget-plugins check <robot>``: check a robot
    plugin (exit 1 naming each problem, a broken plugin included)."""
    import argparse

    from retarget_framework.plugins import GROUPS, broken_plugins, registered_entries

    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["check"]:
        _check_main(argv[1:])
        return
    parser = argparse.ArgumentParser(
        prog="retarget-plugins",
        description="List the installed retarget_framework plugins (and those that failed "
        "to load). 'retarget-plugins check <robot>' checks a robot plugin.",
    )
    parser.add_argument("--group", help=f"only this config group ({', '.join(sorted(GROUPS))})")
    args = parser.parse_args(argv)
    if args.group is not None and args.group not in GROUPS:
        parser.error(f"unknown group {args.group!r}; valid groups: {choices(GROUPS)}")
    try:
        entries = registered_entries()
    except RetargetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    _print_table(
        ("group", "name", "provider", "description"),
        [
            (r.entry.group, r.entry.name, r.distribution, r.entry.description)
            for r in entries
            if args.group is None or r.entry.group == args.group
        ],
    )
    broken = broken_plugins()
    if broken:
        print("\nbroken (failed to load; runs go on without them: fix or uninstall each):")
        _print_table(
            ("distribution", "entry point", "target", "cause"),
            [(b.distribution, b.entry_point, b.target, b.cause) for b in broken],
        )


def _print_table(header: tuple[str, ...], rows: list[tuple[str, ...]]) -> None:
    """Columns padded to their widest cell; the last column is left ragged."""
    widths = [max([len(h)] + [len(row[i]) for row in rows]) for i, h in enumerate(header[:-1])]
    for row in [header, *rows]:
        cells = [c.ljust(w) for c, w in zip(row[:-1], widths, strict=True)]
        print("  ".join([*cells, row[-1]]))


def _check_main(argv: list[str]) -> None:
    """``retarget-plugins check <robot>``: see :mod:`retarget_framework.robot_check`."""
    import argparse

    from retarget_framework import progress
    from retarget_framework.robot_check import (
        FK_SAMPLES,
        ROUND_TRIP_FRAMES,
        check_robot,
        installed_plugins_load,
        load_robot,
    )

    parser = argparse.ArgumentParser(
        prog="retarget-plugins check",
        description="Load a robot in Pinocchio, Placo and MuJoCo; check its frames, limits, "
        "presets and reference pose; run every solver's round trip on it.",
    )
    parser.add_argument(
        "robot",
        help="an installed robot (see 'retarget-plugins --group robot') or a robot's YAML "
        "description file",
    )
    parser.add_argument("--solver", action="append", help="only this solver (repeatable)")
    parser.add_argument("--fk-samples", type=int, default=FK_SAMPLES)
    parser.add_argument("--frames", type=int, default=ROUND_TRIP_FRAMES, help="round-trip frames")
    args = parser.parse_args(argv)
    progress.set_enabled(False)
    try:
        robot = load_robot(args.robot)
        report = check_robot(
            robot, solvers=args.solver, fk_samples=args.fk_samples, round_trip_frames=args.frames
        )
    except RetargetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    report.results.extend(installed_plugins_load())
    print(report.text())
    if not report.ok:
        sys.exit(1)
