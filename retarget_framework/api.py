"""The public Python API: what ``retarget`` does, callable step by step.

A :class:`Retargeter` is built from the same overrides as the command line (the same
defaults, presets and checks) and exposes each stage on its own, so a script can take the
targets of a sequence, solve them, score a trajectory, or run everything and write the
outputs::

    from retarget_framework.api import Retargeter, score

    with Retargeter(["+robot=haier_s01", "+solver=batched"]) as rt:
        observations = rt.observe("thank_you")
        motion = rt.reconstruct(observations)  # reconstruction, then repair
        targets = rt.targets(motion)
        solution = rt.solve(targets)  # IKResult: q_arms (T, A) [rad], residual (T,)
        metrics = score(solution.q_arms, targets, motion, rt.robot)  # retarget.* means, P95s
        summary = rt.run("outputs/api")  # every stage and sink, as the command line

``retarget`` is this class used once: its task composes the config Hydra gives it and calls
:func:`build_pipeline` and :func:`retarget_framework.engine.run`.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

from retarget_framework.errors import ConfigError, RetargetError, choices
from retarget_framework.ranges import check_ranges

if TYPE_CHECKING:  # the engine and the stages are imported when a pipeline is built, so
    # the command line's checks before Hydra stay light
    from retarget_framework.engine import Pipeline
    from retarget_framework.robot import RobotKinematics
    from retarget_framework.stages.ik_solver import IKResult
    from retarget_framework.types import (
        FloatArray,
        GeometricTargets,
        HandCommands,
        HumanMotion,
        Observations,
    )


def compose(overrides: Sequence[str] = ()) -> Any:
    """The run configuration the command line would compose from ``overrides`` (a
    ``DictConfig``; the plugins' options registered first), or a
    :class:`~retarget_framework.errors.ConfigError` naming a wrong option and the valid ones."""
    from retarget_framework.plugins import register_configs

    register_configs()
    return compose_config([str(o) for o in overrides])


_FULL_KEY = re.compile(r"full_key: (?P<key>[\w.\[\]]+)")


def compose_config(overrides: list[str]) -> Any:
    """The composed config, or a :class:`ConfigError` naming the option that fails and the
    valid options of its node."""
    from hydra import compose, initialize_config_module
    from hydra.errors import HydraException
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    try:
        with initialize_config_module(config_module="retarget_conf", version_base="1.3"):
            return compose("config", overrides=overrides)
    except (HydraException, OmegaConfBaseException) as exc:
        cause = exc.__cause__
        text = str(exc) + ("\n" + str(cause) if cause is not None else "")
        m = _FULL_KEY.search(text)
        hint = ""
        if m:
            parent = m.group("key").rpartition(".")[0]
            rest = [o for o in overrides if not o.lstrip("+~").startswith(m.group("key"))]
            try:
                with initialize_config_module(config_module="retarget_conf", version_base="1.3"):
                    cfg = compose("config", overrides=rest)
                node = OmegaConf.select(cfg, parent) if parent else cfg
                if node is not None and OmegaConf.is_dict(node):
                    keys = [k for k in node if not str(k).startswith("_")]
                    hint = (
                        f"; valid options of {parent or 'the run'}: {choices(map(str, keys))}"
                        if keys
                        else f"; the selected {parent} takes no options"
                    )
                    hint += _options_with_key(parent, m.group("key").rpartition(".")[2])
            except (HydraException, OmegaConfBaseException):
                hint = ""
        lines = [line.strip() for line in text.strip().splitlines()]
        detail = " ".join(
            line
            for line in lines
            if line and not line.startswith(("full_key:", "object_type=", "To append"))
        )
        raise ConfigError(f"invalid option: {detail}{hint}") from exc


def _options_with_key(group: str, key: str) -> str:
    """For an option the selected ``group`` choice lacks: the group's other choices that
    take it (``resample.fps`` under the default ``resample=none`` belongs to
    ``resample=resample``), as a hint, or ""."""
    import dataclasses

    from retarget_framework.plugins import registered_entries

    having = [
        r.entry.name
        for r in registered_entries()
        if r.entry.group == group and key in {f.name for f in dataclasses.fields(r.entry.node)}
    ]
    if not having:
        return ""
    picks = " or ".join(f"{group}={name}" for name in having)
    example = f"{group}={having[0]} {group}.{key}=..."
    return f"; {group}.{key} is an option of {picks}: select it, e.g. {example}"


def _accepts(node: Any, option: str) -> bool:
    """Whether the class a node instantiates takes ``option`` as a constructor argument."""
    import inspect

    from hydra.utils import get_class

    try:
        return option in inspect.signature(get_class(str(node.get("_target_")))).parameters
    except Exception:  # an unresolvable target fails with its own message when built
        return False


def _drop_key(node: Any, key: str) -> None:
    """Remove ``key`` from a DictConfig and every DictConfig nested in it that does not
    take it itself."""
    from omegaconf import DictConfig, ListConfig

    if isinstance(node, DictConfig):
        if key in node and not _accepts(node, key):
            del node[key]
        for value in node.values():
            _drop_key(value, key)
    elif isinstance(node, ListConfig):
        for value in node:
            _drop_key(value, key)


def build_stage(node: Any, what: str) -> Any:
    """``hydra.utils.instantiate`` of a stage node, with the stage's own error (a
    :class:`RetargetError` raised by its constructor) unwrapped from Hydra's, and any
    other failure as a :class:`ConfigError` naming ``what``."""
    from hydra.utils import instantiate

    if node is None:
        raise ConfigError(f"no {what} selected; add {what}=<name>")
    _require_values(node, what)
    check_ranges(node, what)
    try:
        built = instantiate(node, _convert_="all")
    except RetargetError:
        raise
    except Exception as exc:  # Hydra wraps constructor errors in InstantiationException
        cause = exc.__cause__ if isinstance(exc.__cause__, RetargetError) else None
        if cause is not None:
            raise cause from exc
        raise ConfigError(f"cannot build {what}: {exc}") from exc
    return _checked(built, what)


def _checked(built: Any, what: str) -> Any:
    """``built`` if it is what its group's options must build (the stage table's ABC), else
    a :class:`ConfigError` naming the option's class and the ABC. Checked when built, not
    when the plugins register: that would import every option's module (torch for the
    reconstruction) for ``retarget --help``."""
    from retarget_framework.stages.table import STAGES

    head = what.split(".", 1)[0]
    row = next((s for s in STAGES if s.config_key == head), None)
    group, abc = (row.group, row.abc) if row is not None else (head, None)
    if abc is not None and not isinstance(built, abc):
        raise ConfigError(
            f"{what}: the selected option builds {type(built).__name__}, which is not a "
            f"{abc.__name__} (what every option of the {group!r} group must build)"
        )
    return built


def _require_values(node: Any, what: str) -> None:
    """A :class:`ConfigError` naming every option of ``node`` that has no default and was
    not given (``???`` in the schema), instead of OmegaConf's MissingMandatoryValue."""
    from omegaconf import OmegaConf

    if not OmegaConf.is_config(node):
        return
    # Keys come relative to the root config when the node is part of one.
    missing = sorted(str(k).removeprefix(f"{what}.") for k in OmegaConf.missing_keys(node))
    if missing:
        options = ", ".join(f"{what}.{key}=<value>" for key in missing)
        raise ConfigError(f"{what} needs {options} (no default)")


def instantiate_observer(node: Any, seed: int = 0) -> Any:
    """The observer a composed ``observer`` node describes, wrapped in a
    :class:`~retarget_framework.observations.NoisyObserver` when ``observer.noise_px`` > 0.

    ``noise_px`` is the framework's option (every observer node has it, see
    ``plugins.manager.register_configs``): it is removed from the node, and from any
    observer node nested in it (the multi observer's sources), before Hydra instantiates
    it, unless the observer class takes it itself. Build observer nodes with this, not
    with ``hydra.utils.instantiate`` directly.
    """
    from omegaconf import OmegaConf

    from retarget_framework.observations import NOISE_OPTION, NoisyObserver

    if node is None:
        raise ConfigError("no observer selected; add observer=<name>")
    _require_values(node, "observer")
    check_ranges(node, "observer")
    node = OmegaConf.create(OmegaConf.to_container(node, resolve=True))
    noise = 0.0 if _accepts(node, NOISE_OPTION) else node.get(NOISE_OPTION, 0.0)
    _drop_key(node, NOISE_OPTION)
    observer = build_stage(node, "observer")
    if noise in (0, 0.0, None):
        return observer
    return NoisyObserver(observer, noise, seed)


def build_pipeline(cfg: Any) -> tuple[Pipeline, dict[str, Any]]:
    """Every stage of a composed config, instantiated (the observer first: it refuses a bad
    input before anything else is built), and the resolved settings the report records."""
    from omegaconf import OmegaConf

    from retarget_framework.conditioning import parse_conditioning
    from retarget_framework.engine import Pipeline
    from retarget_framework.stages.table import STAGES

    built: dict[str, Any] = {}
    for s in STAGES:  # in pipeline order: the observer first
        node = cfg.get(s.config_key)
        if s.cardinality == "component":
            continue  # built inside the stages that name it (reconstruction.human: ${human})
        if s.group == "observer":
            built[s.attribute] = instantiate_observer(node, int(cfg.get("seed", 0)))
        elif s.cardinality == "many":
            nodes = node or {}
            built[s.attribute] = {
                name: build_stage(n, f"{s.config_key}.{name}") for name, n in nodes.items()
            }
        elif s.cardinality == "optional" and node is None:
            built[s.attribute] = [] if s.attribute == "validators" else None
        elif s.attribute == "validators":  # one validator per run, held as a list
            built[s.attribute] = [build_stage(node, s.config_key)]
        else:
            built[s.attribute] = build_stage(node, s.config_key)
    pipe = Pipeline(**built, conditioning=parse_conditioning(cfg.get("conditioning")))
    container = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(container, dict)
    return pipe, {str(k): v for k, v in container.items()}


def _as_in_a_run() -> Any:
    """The threading a run gives its stages (:func:`retarget_framework.threads.single_threaded`:
    the math libraries on one thread); the reconstruction's floating-point sums depend on
    the thread count, so the stages reproduce a run's results only under it."""
    from retarget_framework.threads import single_threaded

    return single_threaded()


class Retargeter:
    """A configured pipeline, stage by stage (module docstring).

    Args:
        overrides: the command line's overrides (``+robot=...``, ``+solver=...``, any
            ``group=option`` or ``key=value``); the defaults are the command line's.
    """

    def __init__(self, overrides: Sequence[str] = ()) -> None:
        from retarget_framework import progress

        self.config = compose(overrides)
        progress.set_enabled(bool(self.config.get("progress", True)))
        self.pipeline, self.settings = build_pipeline(self.config)

    @property
    def robot(self) -> RobotKinematics:
        """The robot's kinematics (command names, limits, forward kinematics)."""
        return self.pipeline.robot.kinematics

    def sequences(self) -> list[str]:
        """The sequences the observer selected."""
        return self.pipeline.observer.sequences()

    def observe(self, sequence: str) -> Observations:
        """One sequence's observations (keypoints, confidences, camera; truth if known)."""
        return self.pipeline.observer.observe(sequence)

    def reconstruct(self, observations: Observations) -> HumanMotion:
        """The human motion in camera coordinates: the reconstruction, then the repair."""
        with _as_in_a_run():
            motion = self.pipeline.reconstructor.reconstruct(observations)
            return self.pipeline.repairer.repair(motion).motion

    def targets(self, motion: HumanMotion) -> GeometricTargets:
        """The geometric targets of a motion on this robot (eqs. 5-13)."""
        with _as_in_a_run():
            return self.pipeline.targets.extract(motion, self.robot)

    def solve(self, targets: GeometricTargets) -> IKResult:
        """The IK solution of the targets (every frame, with the continuity selection)."""
        pipe = self.pipeline
        if pipe.warm_up is not None:
            pipe.warm_up.wait()
            pipe.warm_up = None
        with _as_in_a_run():
            return pipe.solver.solve(targets, self.robot)

    def hands(self, motion: HumanMotion) -> HandCommands:
        """The hands' states and channel commands of a motion."""
        with _as_in_a_run():
            return self.pipeline.hands.adapt(motion, self.robot)

    def run(self, out_dir: str | Path) -> dict[str, Any]:
        """Run every sequence through every stage and sink into ``out_dir`` (claimed as the
        command line claims its directory: an earlier run's results are never
        overwritten); returns the summary (``summary.json``'s content)."""
        from retarget_framework.engine import run

        return run(self.pipeline, Path(out_dir), self.settings)

    def close(self) -> None:
        """Stop the solver's worker processes (also on leaving a ``with`` block)."""
        self.pipeline.solver.close()

    def __enter__(self) -> Retargeter:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()


def score(
    q_arms: FloatArray,
    targets: GeometricTargets,
    motion: HumanMotion,
    robot: RobotKinematics,
) -> dict[str, float]:
    """The ``retarget.*`` metrics of arm commands ``q_arms`` (T, A) [rad]: the achieved
    geometry against the motion's, in the targets' frame with their palm calibration (means
    and P95s [deg], bilateral relations); NaN where undefined."""
    from retarget_framework.metrics import retarget_errors, retarget_metrics

    errors = retarget_errors(motion, q_arms, robot, targets)
    metrics, _ = retarget_metrics(errors, targets.active, motion.valid)
    return metrics


def score_truth(
    q_arms: FloatArray,
    targets: GeometricTargets,
    motion: HumanMotion,
    observations: Observations,
    robot: RobotKinematics,
) -> dict[str, float]:
    """The ``truth.*`` and ``truth.camera.*`` metrics of ``q_arms`` (T, A) against the
    observer's ground truth (the demo; NaN without one)."""
    from retarget_framework.metrics import truth_retarget_metrics

    metrics, _ = truth_retarget_metrics(observations.truth, motion, q_arms, robot, targets)
    return metrics
