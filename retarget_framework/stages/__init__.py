"""One abstract base class per pipeline stage (DESIGN.md, "The pipeline")."""

from retarget_framework.robot import Robot
from retarget_framework.stages.clearance import ClearanceAdjuster, ClearanceResult
from retarget_framework.stages.filter import Filter
from retarget_framework.stages.hand_adapter import HandAdapter
from retarget_framework.stages.human_model import HumanModel
from retarget_framework.stages.ik_solver import IKSolver
from retarget_framework.stages.metric import Measurement, Metric
from retarget_framework.stages.observer import Observer
from retarget_framework.stages.reconstructor import Reconstructor
from retarget_framework.stages.repairer import Repairer
from retarget_framework.stages.sink import RunContext, SequenceResult, Sink
from retarget_framework.stages.target_extractor import TargetExtractor
from retarget_framework.stages.validator import Validator

__all__ = [
    "ClearanceAdjuster",
    "ClearanceResult",
    "Filter",
    "HandAdapter",
    "HumanModel",
    "IKSolver",
    "Measurement",
    "Metric",
    "Observer",
    "Reconstructor",
    "Repairer",
    "Robot",
    "RunContext",
    "SequenceResult",
    "Sink",
    "TargetExtractor",
    "Validator",
]
