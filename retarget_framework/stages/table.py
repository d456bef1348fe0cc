"""The stage table: every config group of the pipeline, the ABC its options build, how many
a run has, and where its time is counted. One table, in pipeline order; the plugin entry
check, the run schema, the pipeline's construction and description, and the per-stage
timing are derived from it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from retarget_framework.robot import Robot
from retarget_framework.stages.clearance import ClearanceAdjuster
from retarget_framework.stages.filter import Filter
from retarget_framework.stages.hand_adapter import HandAdapter
from retarget_framework.stages.human_model import HumanModel
from retarget_framework.stages.ik_solver import IKSolver
from retarget_framework.stages.metric import Metric
from retarget_framework.stages.observer import Observer
from retarget_framework.stages.reconstructor import Reconstructor
from retarget_framework.stages.repairer import Repairer
from retarget_framework.stages.sink import Sink
from retarget_framework.stages.target_extractor import TargetExtractor
from retarget_framework.stages.validator import Validator

Cardinality = Literal["one", "optional", "many", "component"]


@dataclass(frozen=True)
class Stage:
    """One config group.

    Attributes:
        group: the config group (``group=<option>`` on the command line).
        abc: what every option's ``_target_`` builds.
        cardinality: ``one`` (a run needs it), ``optional`` (``group=none`` or absent),
            ``many`` (named instances: ``sinks.<name>``), ``component`` (built inside
            another stage's node, e.g. ``reconstruction.human: ${human}``, not by the run).
        attribute: the :class:`~retarget_framework.engine.Pipeline` field that holds it.
        timing: the clock's name for its time (``timing.<timing>_s``); None: not timed.
        key: the run config's key holding the selection (default: the group).
    """

    group: str
    abc: type
    cardinality: Cardinality
    attribute: str
    timing: str | None
    key: str = ""

    @property
    def config_key(self) -> str:
        return self.key or self.group


STAGES: tuple[Stage, ...] = (
    Stage("observer", Observer, "one", "observer", "observe"),
    Stage("human", HumanModel, "component", "", None),
    Stage("reconstruction", Reconstructor, "one", "reconstructor", "reconstruct"),
    Stage("repair", Repairer, "one", "repairer", "repair"),
    Stage("targets", TargetExtractor, "one", "targets", "targets"),
    Stage("solver", IKSolver, "one", "solver", "ik"),
    Stage("robot", Robot, "one", "robot", None),
    Stage("hands", HandAdapter, "one", "hands", "hands"),
    Stage("clearance", ClearanceAdjuster, "optional", "clearance", "clearance"),
    Stage("filter", Filter, "one", "filter", "filter"),
    Stage("resample", Filter, "one", "resample", "filter"),
    Stage("limits", Filter, "optional", "limits", "limits"),
    Stage("metric", Metric, "many", "metrics", None, key="metrics"),
    Stage("validator", Validator, "optional", "validators", "validate"),
    Stage("sink", Sink, "many", "sinks", "sinks", key="sinks"),
)
GROUPS: dict[str, type] = {s.group: s.abc for s in STAGES}  # group -> the ABC it builds
# The clock's stages, in pipeline order (timing.<name>_s of every run's metrics).
TIMED_STAGES: tuple[str, ...] = tuple(dict.fromkeys(s.timing for s in STAGES if s.timing))


def stage(group: str) -> Stage:
    """The table's row of ``group``."""
    for s in STAGES:
        if s.group == group:
            return s
    raise KeyError(group)
