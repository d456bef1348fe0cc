"""Command line: ``retarget`` (a Hydra app) and ``retarget-plugins``."""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Any

from retarget_framework.api import build_pipeline
from retarget_framework.arguments import (
    check_appended,
    check_arguments,
    check_bare_words,
    check_input_path,
    check_overrides,
    product_help,
    warn_broken_plugins,
)
from retarget_framework.errors import ConfigError, RetargetError, choices
from retarget_framework.interrupts import stops_quietly
from retarget_framework.pipes import quiet_on_closed_stdout
from retarget_framework.threads import no_blas_thread_pool

log = logging.getLogger("retarget")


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
