"""The engine: runs the configured stages over every sequence, generically.

It knows the stage ABCs only; every stage object comes from ``hydra.utils.instantiate``
of the selected config entry. Per sequence, with per-stage timing:

observe → reconstruct → repair → targets → ik → hands → conditioning (the run's ordered
list of command stages, :mod:`retarget_framework.conditioning`) → metrics (every
configured family, on the finished result) → validate → sinks

Metrics are taken on the conditioned commands on the motion's frames (the paper's common
output stage, before any resampling), so their frames align with the human motion; a
retimed trajectory (``limits=retime``) is measured on the path it follows, and its
``temporal.*`` step statistics on the retimed commands themselves (what a robot is sent).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from retarget_framework.conditioning import (
    DEFAULT_CONDITIONING,
    STEPS,
    Conditioning,
    Step,
    describe_steps,
)
from retarget_framework.errors import ConfigError, InputError, RetargetError
from retarget_framework.ik.warm_up import BackgroundWarmUp, start_warm_up
from retarget_framework.interrupts import signal_of
from retarget_framework.io import (
    INCOMPLETE_MARKER,
    atomic_write_json,
    atomic_write_text,
    claim_run_dir,
    safe_child,
    sequence_folder,
    sequence_folders,
)
from retarget_framework.metrics_temporal import (
    validation_basic,
    validation_limits,
)
from retarget_framework.robot import Robot, RobotKinematics
from retarget_framework.stages import (
    ClearanceAdjuster,
    Filter,
    HandAdapter,
    IKSolver,
    Metric,
    Observer,
    Reconstructor,
    Repairer,
    RunContext,
    SequenceResult,
    Sink,
    TargetExtractor,
    Validator,
)
from retarget_framework.stages.table import STAGES, TIMED_STAGES, stage
from retarget_framework.temporal import frame_ranges
from retarget_framework.threads import single_threaded
from retarget_framework.types import (
    BoolArray,
    HandCommands,
    IKResult,
    Observations,
    RobotTrajectory,
)

log = logging.getLogger(__name__)

# A directory holding any of these holds an earlier run's results and is never reused.
RESULT_PATTERNS = ("summary.json", "*/trajectory.npz")


@dataclass
class Pipeline:
    """The instantiated stages of one run."""

    observer: Observer
    reconstructor: Reconstructor
    repairer: Repairer
    targets: TargetExtractor
    solver: IKSolver
    robot: Robot
    hands: HandAdapter
    filter: Filter
    resample: Filter
    sinks: dict[str, Sink]
    validators: list[Validator] = field(default_factory=list)
    clearance: ClearanceAdjuster | None = None
    limits: Filter | None = None
    metrics: dict[str, Metric] = field(default_factory=dict)
    # The IK commands → the written trajectory (retarget_framework.conditioning).
    conditioning: tuple[Step, ...] = DEFAULT_CONDITIONING
    # The solver's warm-up helper (ik.warm_up.start_warm_up), waited for before the first solve.
    warm_up: BackgroundWarmUp | None = field(default=None, repr=False)

    def describe(self) -> dict[str, str]:
        """Stage -> repr of its plugin, in the stage table's order (report.md, "What ran")."""
        stages: dict[str, Any] = {}
        for s in STAGES:
            if s.cardinality == "component":
                continue
            value = getattr(self, s.attribute)
            if s.attribute == "validators":
                stages.update({f"validator[{i}]": v for i, v in enumerate(value)})
            elif s.cardinality == "many":
                stages.update({f"{s.group}.{name}": v for name, v in value.items()})
            elif value is not None:
                stages[s.group] = value
        described = {k: repr(v) for k, v in stages.items()}
        described["conditioning"] = describe_steps(self.conditioning)
        return described

    def conditioner(self, clock: _Clock) -> Conditioning:
        """The conditioning list over this pipeline's command stages, timed by ``clock``."""
        stages: dict[str, Filter | ClearanceAdjuster | None] = {
            name: getattr(self, stage(name).attribute) for name in STEPS
        }
        timing = {name: str(stage(name).timing) for name in STEPS}
        return Conditioning(self.conditioning, stages, clock.stage, timing)


class _Clock:
    def __init__(self) -> None:
        self.seconds: dict[str, float] = dict.fromkeys(TIMED_STAGES, 0.0)

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] += time.perf_counter() - start


def _trajectory(
    sequence: str,
    robot: RobotKinematics,
    q_arms: np.ndarray,
    hands: HandCommands,
    fps: float,
    residual: np.ndarray,
) -> RobotTrajectory:
    T = q_arms.shape[0]
    q = np.empty((T, robot.n_commands))
    q[:, : robot.arm_dof] = q_arms
    for side in range(2):
        q[:, robot.hand_slice(side)] = hands.channels[:, side]
    return RobotTrajectory(
        sequence=sequence,
        q=q,
        names=robot.command_names,
        fps=fps,
        t=np.arange(T) / fps,
        residual=residual,
        hand_states=hands.states,
    )


def run_sequence(
    pipe: Pipeline,
    observations: Observations,
    clock: _Clock,
    out_dir: Path,
    settings: dict,
    folder: str | None = None,
) -> dict[str, Any]:
    """Run every stage after observation on one sequence and write its outputs into
    ``out_dir / folder`` (default: :func:`~retarget_framework.io.sequence_folder`)."""
    with single_threaded():  # see retarget_framework.threads
        return _run_sequence(pipe, observations, clock, out_dir, settings, folder)


def _run_sequence(
    pipe: Pipeline,
    observations: Observations,
    clock: _Clock,
    out_dir: Path,
    settings: dict,
    folder: str | None,
) -> dict[str, Any]:
    robot = pipe.robot.kinematics
    seq = observations.sequence
    if observations.frames == 0:
        raise InputError(
            f"sequence {seq!r} holds no frame (an empty file or directory, or a frame range "
            "that selects nothing): nothing to retarget"
        )
    # The output length before any work: a degenerate resampling fails now, not at the end.
    planned = pipe.resample.planned_frames(observations.frames, observations.fps)
    if planned != observations.frames:
        log.info(
            "sequence %s: the trajectory will have %d frames (%r)", seq, planned, pipe.resample
        )
    with clock.stage("reconstruct"):
        motion = pipe.reconstructor.reconstruct(observations)
    with clock.stage("repair"):
        reconstructed = motion
        repaired = pipe.repairer.repair(motion)
        motion = repaired.motion
    with clock.stage("targets"):
        targets = pipe.targets.extract(motion, robot)
    with clock.stage("ik"):
        if pipe.warm_up is not None:
            pipe.warm_up.wait()
            pipe.warm_up = None
        ik = pipe.solver.solve(targets, robot)
    with clock.stage("hands"):
        hands = pipe.hands.adapt(motion, robot)
    commands = _trajectory(seq, robot, ik.q_arms, hands, motion.fps, ik.residual)
    conditioned = pipe.conditioner(clock).run(commands, robot)
    final = conditioned.final
    metrics: dict[str, Any] = {"sequence": seq, "frames": observations.frames}
    metrics.update(repaired.metrics)
    result = SequenceResult(
        observations=observations,
        motion=motion,
        targets=targets,
        ik=ik,
        hands=hands,
        trajectory_before_filter=conditioned.before_filter,
        trajectory=final,
        robot=robot,
        metrics=metrics,
        trajectory_at_motion=conditioned.at_motion,
        trajectory_timed=conditioned.timed,
        clearance=conditioned.clearance,
        motion_before_repair=reconstructed,
    )
    for name, family in pipe.metrics.items():
        try:
            measured = family.measure(result)
        except RetargetError:
            raise
        except Exception as exc:
            raise RetargetError(f"metrics.{name} failed on sequence {seq!r}: {exc}") from exc
        metrics.update(measured.values)
        result.nan_reasons.update(measured.nan_reasons)
        result.series.update(measured.series)
    with clock.stage("validate"):
        metrics.update(validation_basic(final.q, robot.lower, robot.upper))
        m, reasons = validation_limits(
            final.q, final.t, robot.velocity_limit, robot.acceleration_limit
        )
        metrics.update(m)
        result.nan_reasons.update(reasons)
        for validator in pipe.validators:
            metrics.update(validator.validate(final, robot))
    metrics["limits.retimed_duration_s"] = float(final.t[-1] - final.t[0]) if final.frames else 0.0
    result.warnings.extend(
        [*robot.notes, *motion.notes, *targets.notes, *hands.notes, *conditioned.notes]
    )
    result.warnings.extend(_safety_warnings(metrics, conditioned.last_infeasible))
    result.warnings.extend(_ik_warnings(ik, metrics))
    seq_dir = safe_child(out_dir, folder if folder is not None else sequence_folder(seq))
    seq_dir.mkdir(parents=True, exist_ok=True)
    for key in TIMED_STAGES:
        metrics[f"timing.{key}_s"] = clock.seconds[key]
    total = sum(clock.seconds.values())
    metrics["timing.frames_per_second"] = observations.frames / total if total > 0 else float("nan")
    context = RunContext(sequence_dir=seq_dir, stages=pipe.describe(), settings=settings)
    _write(pipe.sinks, result, context, clock)
    return metrics


def _ik_warnings(ik: IKResult, metrics: dict[str, Any]) -> list[str]:
    """The IK's frame counts into ``metrics``; what its fallbacks and budgets mean, said."""
    warnings = []
    unconverged = int((~ik.converged).sum())
    fallback = ik.fallback if ik.fallback is not None else np.zeros(ik.converged.shape, bool)
    metrics["ik.unconverged_frames"] = unconverged
    metrics["ik.fallback_frames"] = int(fallback.sum())
    if fallback.any():
        warnings.append(
            f"IK found no valid configuration on {int(fallback.sum())} frame(s) (frames "
            f"{frame_ranges(fallback)}): they hold the reference configuration"
        )
    if unconverged > fallback.sum():
        late = ~ik.converged & ~fallback
        warnings.append(
            f"IK stopped at its iteration budget on {int(late.sum())} frame(s) (frames "
            f"{frame_ranges(late)}); the best candidate found is used"
        )
    return warnings


def _write(
    sinks: Mapping[str, Sink], result: SequenceResult, context: RunContext, clock: _Clock
) -> None:
    """Every sink, in configuration order (the trajectory first), so a failing later sink
    cannot lose the trajectory. ``timing.sinks_s`` is the time of the sinks before the
    first one that publishes the metrics, the same in every file that shows them."""
    metrics = result.metrics
    sinks_start = time.perf_counter()
    published = False
    with clock.stage("sinks"):
        for name, sink in sinks.items():
            if not published:
                metrics["timing.sinks_s"] = time.perf_counter() - sinks_start
                published = sink.publishes_metrics
            try:
                sink.write(result, context)
            except RetargetError:
                raise
            except Exception as exc:
                raise RetargetError(
                    f"sink {name!r} failed on sequence {result.observations.sequence!r}: {exc}"
                ) from exc
    if not published:
        metrics["timing.sinks_s"] = clock.seconds["sinks"]


def _safety_warnings(metrics: Mapping[str, Any], infeasible: BoolArray | None = None) -> list[str]:
    """What makes the written commands unsafe to send as they are: said in the report and
    at the end of the run (``validator.strict=true`` makes the run exit non-zero)."""
    out = []
    clear = metrics.get("validation.clearance_violations")
    if isinstance(clear, int) and clear > 0:
        where = (
            f" (clearance stage: frames {frame_ranges(infeasible)})"
            if infeasible is not None and infeasible.any()
            else ""
        )
        out.append(
            f"UNSAFE: {clear} frame(s) of the written trajectory have the arms closer than "
            f"the clearance margin{where}; validation.clearance_violations"
        )
    for key, what in (
        ("validation.velocity_violations", "joint steps faster than the velocity limits"),
        ("validation.acceleration_violations", "joint accelerations beyond the limits"),
        ("validation.joint_limit_violations", "commands outside the joint limits"),
    ):
        value = metrics.get(key)
        if isinstance(value, int) and value > 0:
            out.append(f"UNSAFE: {value} {what} in the written trajectory; {key}")
    return out


def claim_output_dir(requested: Path) -> tuple[Path, bool]:
    """The directory this run's results go to, claimed for it alone, and whether the
    claim created it.

    The README's contract ("What a run writes"): a directory that already holds results,
    or in which another run is writing, is never reused; the run goes to ``<dir>-1``,
    ``<dir>-2``, ... instead and says so. Taking the next free name rather than refusing
    keeps a repeated ``output.dir=`` (and a reused sweep directory) working without ever
    touching earlier results. The claim is the exclusive creation of the ``INCOMPLETE``
    marker (:func:`~retarget_framework.io.claim_run_dir`), so two runs started at once
    cannot both take one directory.
    """
    requested = requested.resolve()
    out_dir, created = claim_run_dir(requested, INCOMPLETE_MARKER, RESULT_PATTERNS)
    if out_dir != requested:
        log.warning(
            "%s already holds results or another run's %s marker; this run writes to %s",
            requested,
            INCOMPLETE_MARKER,
            out_dir,
        )
    return out_dir, created


def _discard(out_dir: Path, written: list[Path], created: bool) -> None:
    """After a failure before any sequence was written, leave no output behind: the files
    this run wrote (the marker, its record) go, and the directory if the run created it."""
    for path in written:
        path.unlink(missing_ok=True)
    for directory in sorted({p.parent for p in written}, key=lambda d: -len(d.parts)):
        if directory != out_dir and directory.is_dir() and not any(directory.iterdir()):
            directory.rmdir()
    if created and out_dir.is_dir() and not any(out_dir.iterdir()):
        out_dir.rmdir()


def run(
    pipe: Pipeline,
    out_dir: Path,
    settings: dict[str, Any],
    record: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """Run every sequence of the observer; write ``summary.json``; return the summary.

    The summary is ``{"sequences": {name: metrics}, "directories": {name: folder},
    "unsafe": {name: [what is unsafe]}, "strict": bool}``: the original names, each
    sequence's folder in the run directory (:func:`~retarget_framework.io.sequence_folders`:
    distinct even for names that sanitise alike), the sequences whose written trajectory
    violates clearance, velocity or position limits, and whether a validator is strict.

    ``out_dir`` is claimed first (:func:`claim_output_dir`); ``record`` (a path relative
    to the claimed directory → its text, e.g. the Hydra record ``.hydra/*.yaml``) is
    written into it before any result, so the files beside the results always describe
    the run that wrote them. While the run goes on the directory holds an ``INCOMPLETE``
    marker naming the sequences complete so far. If the run fails or is interrupted
    before any sequence is written, the marker and the record (and a directory the run
    created) are removed; if later, the marker stays beside the sequences already
    written, naming them and what stopped the run. An interrupt (``KeyboardInterrupt``,
    or :class:`~retarget_framework.interrupts.Terminated` for SIGTERM under the command
    line) leaves with a note saying where they are.
    """
    names = pipe.observer.sequences()
    if not names:
        raise ConfigError("the observer selected no sequence")
    folders = sequence_folders(names)
    out_dir, created = claim_output_dir(out_dir)
    marker = out_dir / INCOMPLETE_MARKER
    written = [marker]
    summary: dict[str, Any] = {"sequences": {}, "directories": {}}
    # The first run after an install compiles the solver's kernels: in a helper, on
    # another core, while the first sequence is observed and reconstructed.
    pipe.warm_up = start_warm_up(pipe.solver, lambda: pipe.robot.kinematics)
    try:
        atomic_write_text(marker, _marker_text([]))
        for relative, text in (record or {}).items():
            path = out_dir / relative
            written.append(path)
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(path, text)
        for name in names:
            clock = _Clock()
            with clock.stage("observe"):
                observations = pipe.observer.observe(name)
            log.info(
                "sequence %s: %d frames at %.1f fps", name, observations.frames, observations.fps
            )
            summary["sequences"][name] = run_sequence(
                pipe, observations, clock, out_dir, settings, folders[name]
            )
            summary["directories"][name] = folders[name]
            atomic_write_text(marker, _marker_text(list(summary["sequences"])))
    except BaseException as exc:
        pipe.solver.close()
        done = list(summary["sequences"])
        ours = {out_dir / p.relative_to(out_dir).parts[0] for p in written}
        kept = bool(done) or not all(p in ours for p in out_dir.iterdir())
        if kept:
            atomic_write_text(marker, _marker_text(done, stopped_by=_cause(exc)))
        else:
            _discard(out_dir, written, created)
        if isinstance(exc, KeyboardInterrupt):  # the command line's one line says where
            exc.add_note(
                f"{len(done)} complete sequence(s) kept in {out_dir} (listed in its "
                f"{INCOMPLETE_MARKER} marker)"
                if kept
                else "no sequence had finished; nothing was kept"
            )
        raise
    pipe.solver.close()
    unsafe = {n: w for n, m in summary["sequences"].items() if (w := _safety_warnings(m))}
    summary["unsafe"] = unsafe
    summary["strict"] = any(v.strict for v in pipe.validators)
    atomic_write_json(out_dir / "summary.json", summary, sort_keys=True)
    marker.unlink()
    summary["output_dir"] = str(out_dir)
    return summary


def _marker_text(done: list[str], stopped_by: str | None = None) -> str:
    """The ``INCOMPLETE`` marker: the sequences complete so far, rewritten after each one,
    so that even a run killed outright (SIGKILL, a lost machine) says what survived it."""
    names = ", ".join(done) if done else "none"
    if stopped_by is None:
        return f"this run has not finished; complete sequences so far: {names}\n"
    return f"this run stopped before it finished ({stopped_by}); complete sequences: {names}\n"


def _cause(exc: BaseException) -> str:
    """What stopped a run, for its marker: the signal of an interrupt, else the error."""
    if isinstance(exc, KeyboardInterrupt):
        return f"interrupted by {signal_of(exc).name}"
    return type(exc).__name__
