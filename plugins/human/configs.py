"""Configurations of the built-in human models (``rig`` and ``mhr``) and their
config-store entries.

Both models are torch code; their configurations live here, apart from them, so that
registering the plugins (which every ``retarget`` command does before it reads its
input) imports no torch. The ``_target_`` strings name the implementations, imported
only when a run builds the model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from retarget_framework.plugins import ConfigEntry
from retarget_framework.ranges import at_least, ranges

# LBFGS iterations of the batched polish in fit_to_landmarks. 30, not 100: the unified
# reconstruction (the fit's consumer in a run) re-optimises every frame from it, and its
# Table I figures on the 16 demo sequences are the same either way (hand 2D 3.08/6.18 vs
# 3.08/6.23 px, fingertip 40.1 vs 40.2 mm), while the polish was over half its time.
FIT_POLISH_ITERATIONS = 30
FIT_POLISH_CHUNK_FRAMES = 256

# Skeleton joint indices of MHR (formats.md §1.5, verified against SAM 3D Body's joint
# coords); pairs are (left, right).
DEFAULT_NECK_JOINT = 110  # c_neck
DEFAULT_SHOULDER_JOINTS = (75, 39)  # l_uparm, r_uparm (= MHR70 shoulders, 0 cm)
DEFAULT_ELBOW_JOINTS = (76, 40)  # l_lowarm, r_lowarm (MHR70 elbows are 1-2 cm off)
DEFAULT_WRIST_JOINTS = (78, 42)  # l_wrist, r_wrist


@ranges(
    fit_iterations=at_least(0, "L-BFGS steps; 0 = no fit"),
    fit_chunk_frames=at_least(1, "[frames]"),
)
@dataclass
class RigConfig:
    """``human=rig``: the project's own MHR-like rig (no assets needed).

    Attributes:
        dtype: torch dtype of forward and fit, ``float64`` or ``float32``.
        fit_iterations: LBFGS iterations polishing the closed-form fit.
        fit_chunk_frames: the polish solves the frames it refines in consecutive groups of
            at most this many, one LBFGS each: a frame's result depends on its group only,
            not on the sequence's length (a fixed iteration budget spread over one problem
            of every frame refines each frame less the longer the sequence), and time and
            memory (LBFGS keeps 100 steps of every variable) grow linearly with it.
    """

    _target_: str = "retarget_plugins.human.rig.model.RigHumanModel"
    dtype: str = "float64"
    fit_iterations: int = FIT_POLISH_ITERATIONS
    fit_chunk_frames: int = FIT_POLISH_CHUNK_FRAMES


@ranges(
    neck_joint=at_least(0, "a joint index of the model"),
)
@dataclass
class MHRConfig:
    """``human=mhr``: Meta's MHR via ``torch.jit.load(model_path)``.

    Attributes:
        model_path: the TorchScript asset ``mhr_model.pt`` (required to run).
        dtype: dtype MHR is evaluated in (its buffers are float32).
        neck_joint, shoulder_joints, elbow_joints, wrist_joints: skeleton joint indices
            of the body landmarks, pairs as (left, right).
        hand_joints: (2, 21) skeleton joints of the OpenPose hand landmarks (left,
            right); ``None`` = formats.md's layout.
    """

    _target_: str = "retarget_plugins.human.mhr.MHRHumanModel"
    model_path: str | None = None
    dtype: str = "float32"
    neck_joint: int = DEFAULT_NECK_JOINT
    shoulder_joints: list[int] = field(default_factory=lambda: list(DEFAULT_SHOULDER_JOINTS))
    elbow_joints: list[int] = field(default_factory=lambda: list(DEFAULT_ELBOW_JOINTS))
    wrist_joints: list[int] = field(default_factory=lambda: list(DEFAULT_WRIST_JOINTS))
    hand_joints: list[list[int]] | None = None


def config_entries() -> list[ConfigEntry]:
    return [
        ConfigEntry(
            "human",
            "rig",
            RigConfig,
            "the project's differentiable MHR-named upper-body and hand rig (no assets)",
        ),
        ConfigEntry(
            "human",
            "mhr",
            MHRConfig,
            "Meta's MHR body model from its TorchScript asset (human.model_path=mhr_model.pt)",
        ),
    ]
