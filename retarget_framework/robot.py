"""Robot interface: a description (URDF + semantics) and the kinematics every stage shares.

A robot plugin implements :class:`Robot` (one abstract method, :meth:`Robot.description`).
Everything robot-specific — joint names, frames, limits, presets, the reference pose —
lives in the plugin's :class:`RobotDescription`; the engine and solvers read it through
:class:`RobotKinematics` and never name a joint.

Command layout (``C`` entries): left arm joints, right arm joints, left hand channels,
right hand channels. Arm commands are joint angles [rad]; a hand channel is the angle of
its driving joint [rad]; URDF ``<mimic>`` joints follow their driver.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from retarget_framework.errors import RobotDescriptionError, choices
from retarget_framework.types import SIDES, FloatArray

if TYPE_CHECKING:
    from retarget_framework.batch_kinematics import BatchKinematics

LIMIT_TOLERANCE_RAD = 1e-9  # slack when checking values against joint limits [rad]


@dataclass(frozen=True)
class ArmSpec:
    """One arm's joints (proximal to distal) and the frames the geometry is read from.

    ``palm_frame`` follows the human convention: x forward (wrist toward the middle
    finger), y lateral (index toward little finger), z = x × y.
    """

    joints: tuple[str, ...]
    shoulder_frame: str
    elbow_frame: str
    wrist_frame: str
    palm_frame: str
    collision_links: tuple[str, ...] = ()  # links checked for cross-arm clearance


@dataclass(frozen=True)
class HandSpec:
    """One hand's command channels and its calibrated handshape presets.

    Attributes:
        channels: driving joint names, one per command channel.
        presets: state name -> channel values [rad], one per channel.
        substitutes: state the hand cannot form -> the feasible state used instead
            (reported in the run's report).
    """

    channels: tuple[str, ...]
    presets: Mapping[str, tuple[float, ...]]
    substitutes: Mapping[str, str] = field(default_factory=dict)
    reference_state: str = "open"

    def preset(self, state: str) -> tuple[float, ...]:
        state = self.substitutes.get(state, state)
        if state not in self.presets:
            raise RobotDescriptionError(
                f"hand preset {state!r} is not defined; valid: {choices(self.presets)}"
            )
        return tuple(self.presets[state])


@dataclass(frozen=True)
class RobotDescription:
    """Everything the framework needs to know about a robot."""

    name: str
    urdf_path: Path
    arms: tuple[ArmSpec, ArmSpec]  # (left, right)
    hands: tuple[HandSpec, HandSpec]  # (left, right)
    reference: Mapping[str, float]  # arm joint -> angle [rad] of the relaxed reference pose
    locked: Mapping[str, float] = field(default_factory=dict)  # joints held fixed [rad]
    package_dirs: tuple[Path, ...] = ()  # where ``package://`` mesh URIs resolve
    mujoco_compatible: bool = True
    notes: tuple[str, ...] = ()  # facts about the robot every run's report states
    # command -> acceleration limit [rad/s^2]; URDF has no such attribute, so a plugin
    # states them here (commands not named have none). Velocity limits come from the
    # URDF's <limit velocity=...>; ``velocity_limits`` [rad/s] overrides them per command.
    acceleration_limits: Mapping[str, float] = field(default_factory=dict)
    velocity_limits: Mapping[str, float] = field(default_factory=dict)


class Robot(ABC):
    """A robot plugin. Subclasses provide the description; kinematics are built from it."""

    @abstractmethod
    def description(self) -> RobotDescription:
        """The robot's URDF and semantics."""

    @functools.cached_property
    def kinematics(self) -> RobotKinematics:
        return RobotKinematics(self.description())

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.description().name!r})"


class ArmFeatures(NamedTuple):
    """Geometry of both arms at one configuration, robot base frame [m]."""

    shoulder: FloatArray  # (H, 3)
    elbow: FloatArray  # (H, 3)
    wrist: FloatArray  # (H, 3)
    palm_rotation: FloatArray  # (H, 3, 3)


@dataclass(frozen=True)
class MimicJoint:
    joint: str
    driver: str
    multiplier: float
    offset: float


def parse_mimics(urdf_path: Path) -> tuple[MimicJoint, ...]:
    """Read ``<mimic>`` couplings from a URDF (Pinocchio keeps mimic joints as joints)."""
    try:
        root = ET.parse(urdf_path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise RobotDescriptionError(f"cannot read URDF {urdf_path}: {exc}") from exc
    mimics = []
    for joint in root.iter("joint"):
        mimic = joint.find("mimic")
        if mimic is not None:
            mimics.append(
                MimicJoint(
                    joint=joint.attrib["name"],
                    driver=mimic.attrib["joint"],
                    multiplier=float(mimic.attrib.get("multiplier", 1.0)),
                    offset=float(mimic.attrib.get("offset", 0.0)),
                )
            )
    return tuple(mimics)


class RobotKinematics:
    """Pinocchio model of a robot description, with the command <-> configuration maps.

    Only the 1-DoF revolute/prismatic joints named in the description are driven; every
    other joint sits at its ``locked`` value (or 0). The base is fixed.

    Attributes:
        model: the Pinocchio model (fixed base).
        notes: the description's notes plus one per hand substitute (for the report).
        command_names: ``C`` command names in the documented order.
        arm_dof: ``A`` = number of arm joints over both arms.
        lower, upper: (C,) command limits [rad].
        velocity_limit: (C,) |q̇| bound per command [rad/s] from the URDF's ``velocity``
            attribute; ``inf`` where the URDF gives none (0 or missing).
        acceleration_limit: (C,) |q̈| bound per command [rad/s²] from
            ``RobotDescription.acceleration_limits``; ``inf`` where none is stated.
    """

    def __init__(self, description: RobotDescription) -> None:
        import pinocchio as pin

        self.description = description
        path = Path(description.urdf_path)
        if not path.is_file():
            raise RobotDescriptionError(f"robot {description.name!r}: URDF not found at {path}")
        try:
            self.model = pin.buildModelFromUrdf(str(path))
        except (RuntimeError, ValueError) as exc:
            raise RobotDescriptionError(
                f"robot {description.name!r}: Pinocchio cannot load {path}: {exc}"
            ) from exc
        self.data = self.model.createData()
        self.mimics = parse_mimics(path)
        joint_names = list(self.model.names)[1:]
        frame_names = [f.name for f in self.model.frames]

        def joint_q_index(name: str, role: str) -> int:
            if name not in joint_names:
                raise RobotDescriptionError(
                    f"robot {description.name!r}: {role} joint {name!r} is not in {path.name}; "
                    f"joints there: {choices(joint_names)}"
                )
            jid = self.model.getJointId(name)
            if self.model.nqs[jid] != 1:
                raise RobotDescriptionError(
                    f"robot {description.name!r}: {role} joint {name!r} must have one DoF"
                )
            return int(self.model.idx_qs[jid])

        def frame_id(name: str, role: str) -> int:
            if name not in frame_names:
                raise RobotDescriptionError(
                    f"robot {description.name!r}: {role} frame {name!r} is not in {path.name}; "
                    f"frames there: {choices(frame_names)}"
                )
            return int(self.model.getFrameId(name))

        arm_joints = [j for arm in description.arms for j in arm.joints]
        hand_channels = [c for hand in description.hands for c in hand.channels]
        self.command_names: tuple[str, ...] = tuple(arm_joints + hand_channels)
        if len(set(self.command_names)) != len(self.command_names):
            raise RobotDescriptionError(f"robot {description.name!r}: a joint is listed twice")
        self.arm_dof = len(arm_joints)
        self.arm_dof_per_side = tuple(len(arm.joints) for arm in description.arms)
        self.hand_channels_per_side = tuple(len(h.channels) for h in description.hands)
        if len(set(self.hand_channels_per_side)) != 1:
            raise RobotDescriptionError(
                f"robot {description.name!r}: both hands need the same number of channels"
            )
        self.command_q_index = np.array(
            [joint_q_index(n, "command") for n in self.command_names], dtype=np.int64
        )
        self.command_v_index = np.array(
            [self.model.idx_vs[self.model.getJointId(n)] for n in self.command_names],
            dtype=np.int64,
        )
        self.arm_q_index = self.command_q_index[: self.arm_dof]
        self.arm_v_index = self.command_v_index[: self.arm_dof]
        self.locked_q_index = {name: joint_q_index(name, "locked") for name in description.locked}
        self.mimic_q_index = [
            (joint_q_index(m.joint, "mimic"), joint_q_index(m.driver, "mimic driver"), m)
            for m in self.mimics
        ]
        self.frame_ids = {
            role: tuple(
                frame_id(getattr(arm, f"{role}_frame"), f"{side} {role}")
                for side, arm in zip(SIDES, description.arms, strict=True)
            )
            for role in ("shoulder", "elbow", "wrist", "palm")
        }
        lower = np.asarray(self.model.lowerPositionLimit)[self.command_q_index].astype(np.float64)
        upper = np.asarray(self.model.upperPositionLimit)[self.command_q_index].astype(np.float64)
        bad = [n for n, lo, hi in zip(self.command_names, lower, upper, strict=True) if lo > hi]
        if bad:
            raise RobotDescriptionError(
                f"robot {description.name!r}: joints with lower > upper limit: {bad}"
            )
        self.lower, self.upper = lower, upper
        velocity = np.asarray(self.model.velocityLimit)[self.command_v_index].astype(np.float64)
        # Pinocchio reads a missing velocity attribute as 0 (and some exporters write 0):
        # no limit, not a joint that cannot move.
        self.velocity_limit = np.where(np.isfinite(velocity) & (velocity > 0), velocity, np.inf)
        overrides = description.velocity_limits
        unknown_v = sorted(set(overrides) - set(self.command_names))
        bad_v = {n: v for n, v in overrides.items() if not v > 0}
        if unknown_v or bad_v:
            raise RobotDescriptionError(
                f"robot {description.name!r}: velocity_limits [rad/s] "
                + (f"names {unknown_v}, which are not commands; " if unknown_v else "")
                + (f"must be > 0, got {bad_v}; " if bad_v else "")
                + f"commands: {choices(self.command_names)}"
            )
        for name, limit in description.velocity_limits.items():
            self.velocity_limit[list(self.command_names).index(name)] = float(limit)
        unknown = sorted(set(description.acceleration_limits) - set(self.command_names))
        if unknown:
            raise RobotDescriptionError(
                f"robot {description.name!r}: acceleration_limits names {unknown}, which are "
                f"not commands; commands: {choices(self.command_names)}"
            )
        bad_acc = {n: a for n, a in description.acceleration_limits.items() if not a > 0}
        if bad_acc:
            raise RobotDescriptionError(
                f"robot {description.name!r}: acceleration limits must be > 0 [rad/s^2], "
                f"got {bad_acc}"
            )
        self.acceleration_limit = np.array(
            [float(description.acceleration_limits.get(n, np.inf)) for n in self.command_names]
        )
        for name in description.reference:
            if name not in arm_joints:
                raise RobotDescriptionError(
                    f"robot {description.name!r}: reference names {name!r}, which is not an arm "
                    f"joint; arm joints: {choices(arm_joints)}"
                )
        self.reference_commands = self._reference_commands()
        self._check_within_limits("reference configuration", self.reference_commands)
        for side, hand in zip(SIDES, description.hands, strict=True):
            for state, values in hand.presets.items():
                if len(values) != len(hand.channels):
                    raise RobotDescriptionError(
                        f"robot {description.name!r}: {side} preset {state!r} has "
                        f"{len(values)} values, the hand has {len(hand.channels)} channels"
                    )
            for state, target in hand.substitutes.items():
                if target not in hand.presets:
                    raise RobotDescriptionError(
                        f"robot {description.name!r}: {side} substitute {state!r} -> "
                        f"{target!r} names no preset; presets: {choices(hand.presets)}"
                    )
        for side_index, hand in enumerate(description.hands):
            for state in hand.presets:
                cmd = self.reference_commands.copy()
                cmd[self.hand_slice(side_index)] = hand.presets[state]
                self._check_within_limits(f"{SIDES[side_index]} hand preset {state!r}", cmd)
        self.q_reference = self.configuration(self.reference_commands)
        self.notes: tuple[str, ...] = (*description.notes, *self._substitution_notes())

    def _substitution_notes(self) -> list[str]:
        """One note per hand state formed by another preset (``HandSpec.substitutes``):
        the engine puts :attr:`notes` in every run's report, so a handshape the robot
        cannot form is never replaced silently."""
        notes = []
        for side, hand in zip(SIDES, self.description.hands, strict=True):
            for state, used in sorted(hand.substitutes.items()):
                notes.append(
                    f"robot {self.description.name!r}: the {side} hand cannot form "
                    f"{state!r}; it forms {used!r} instead"
                )
        return notes

    # -- layout ---------------------------------------------------------------------------
    def arm_slice(self, side: int) -> slice:
        """Slice of the arm block (A,) — and of the commands (C,) — for one side."""
        start = sum(self.arm_dof_per_side[:side])
        return slice(start, start + self.arm_dof_per_side[side])

    def hand_slice(self, side: int) -> slice:
        """Slice of the commands (C,) holding one hand's channels."""
        n = self.hand_channels_per_side[0]
        start = self.arm_dof + side * n
        return slice(start, start + n)

    @property
    def n_commands(self) -> int:
        return len(self.command_names)

    @property
    def arm_lower(self) -> FloatArray:
        return self.lower[: self.arm_dof]

    @property
    def arm_upper(self) -> FloatArray:
        return self.upper[: self.arm_dof]

    def _reference_commands(self) -> FloatArray:
        cmd = np.zeros(self.n_commands)
        index = {n: i for i, n in enumerate(self.command_names)}
        for name, value in self.description.reference.items():
            cmd[index[name]] = value
        for side, hand in enumerate(self.description.hands):
            cmd[self.hand_slice(side)] = hand.preset(hand.reference_state)
        return cmd

    def _check_within_limits(self, what: str, commands: FloatArray) -> None:
        q = self.configuration(commands)
        lo = np.asarray(self.model.lowerPositionLimit)
        hi = np.asarray(self.model.upperPositionLimit)
        bad = np.flatnonzero((q < lo - LIMIT_TOLERANCE_RAD) | (q > hi + LIMIT_TOLERANCE_RAD))
        if bad.size:
            names = list(self.model.names)
            offending = []
            for qi in bad:
                jid = next(j for j in range(1, self.model.njoints) if self.model.idx_qs[j] == qi)
                offending.append(f"{names[jid]}={q[qi]:.4f} not in [{lo[qi]:.4f}, {hi[qi]:.4f}]")
            raise RobotDescriptionError(
                f"robot {self.description.name!r}: {what} violates joint limits: "
                + "; ".join(offending)
            )

    # -- maps -----------------------------------------------------------------------------
    def configuration(self, commands: FloatArray) -> FloatArray:
        """Full Pinocchio configuration (nq,) from commands (C,), mimics and locks applied."""
        import pinocchio as pin

        q = np.asarray(pin.neutral(self.model), dtype=np.float64).copy()
        for qi_name, qi in self.locked_q_index.items():
            q[qi] = self.description.locked[qi_name]
        q[self.command_q_index] = commands
        for qi, qd, mimic in self.mimic_q_index:
            q[qi] = mimic.multiplier * q[qd] + mimic.offset
        return q

    def configuration_from_arms(self, q_arms: FloatArray) -> FloatArray:
        """Full configuration (nq,) with the arms at ``q_arms`` (A,) and hands at reference."""
        cmd = self.reference_commands.copy()
        cmd[: self.arm_dof] = q_arms
        return self.configuration(cmd)

    def features(self, q: FloatArray) -> ArmFeatures:
        """Shoulder, elbow, wrist positions and palm rotations at configuration q (nq,)."""
        import pinocchio as pin

        pin.framesForwardKinematics(self.model, self.data, q)
        of = self.data.oMf
        return ArmFeatures(
            shoulder=np.array([of[i].translation for i in self.frame_ids["shoulder"]]),
            elbow=np.array([of[i].translation for i in self.frame_ids["elbow"]]),
            wrist=np.array([of[i].translation for i in self.frame_ids["wrist"]]),
            palm_rotation=np.array([of[i].rotation for i in self.frame_ids["palm"]]),
        )

    @functools.cached_property
    def batch(self) -> BatchKinematics:
        """Vectorised FK of the named arm frames (one numpy pass for many configurations)."""
        from retarget_framework.batch_kinematics import BatchKinematics

        return BatchKinematics(self)

    def features_batch(self, q_arms: FloatArray) -> ArmFeatures:
        """:meth:`features` for a sequence of arm configurations (T, A) -> arrays with T first."""
        from retarget_framework.batch_kinematics import frame_index

        poses = self.batch.poses(np.asarray(q_arms, dtype=np.float64).reshape(-1, self.arm_dof))

        def role(name: str) -> list[int]:
            return [frame_index(name, side) for side in range(len(SIDES))]

        return ArmFeatures(
            shoulder=poses.position[:, role("shoulder")],
            elbow=poses.position[:, role("elbow")],
            wrist=poses.position[:, role("wrist")],
            palm_rotation=poses.rotation[:, role("palm")],
        )

    def frame_rotations_batch(self, q_arms: FloatArray, role: str) -> FloatArray:
        """Rotations (T, H, 3, 3) of one named frame role ("wrist", "palm", ...) per side."""
        from retarget_framework.batch_kinematics import frame_index

        poses = self.batch.poses(np.asarray(q_arms, dtype=np.float64).reshape(-1, self.arm_dof))
        return poses.rotation[:, [frame_index(role, side) for side in range(len(SIDES))]]

    @functools.cached_property
    def reference_features(self) -> ArmFeatures:
        return self.features(self.q_reference)

    @functools.cached_property
    def shoulder_width(self) -> float:
        """Distance between the shoulder frames at the reference pose, frontal plane [m]."""
        s = self.reference_features.shoulder
        return float(np.linalg.norm((s[0] - s[1])[1:]))


def build_description(
    *,
    name: str,
    urdf_path: Path,
    arms: Sequence[Mapping[str, Any]],
    hands: Sequence[Mapping[str, Any]],
    reference: Mapping[str, float],
    locked: Mapping[str, float] | None = None,
    package_dirs: Sequence[Path] = (),
    notes: Sequence[str] = (),
    velocity_limits: Mapping[str, float] | None = None,
    acceleration_limits: Mapping[str, float] | None = None,
    mujoco_compatible: bool = True,
) -> RobotDescription:
    """Build a :class:`RobotDescription` from plain (config) mappings."""
    arm_specs = tuple(
        ArmSpec(
            joints=tuple(a["joints"]),
            shoulder_frame=a["shoulder_frame"],
            elbow_frame=a["elbow_frame"],
            wrist_frame=a["wrist_frame"],
            palm_frame=a["palm_frame"],
            collision_links=tuple(a.get("collision_links", ())),
        )
        for a in arms
    )
    hand_specs = tuple(
        HandSpec(
            channels=tuple(h["channels"]),
            presets={k: tuple(float(x) for x in v) for k, v in h["presets"].items()},
            substitutes=dict(h.get("substitutes", {})),
            reference_state=h.get("reference_state", "open"),
        )
        for h in hands
    )
    if len(arm_specs) != 2 or len(hand_specs) != 2:
        raise RobotDescriptionError(f"robot {name!r}: needs exactly two arms and two hands")
    return RobotDescription(
        name=name,
        urdf_path=Path(urdf_path),
        arms=(arm_specs[0], arm_specs[1]),
        hands=(hand_specs[0], hand_specs[1]),
        reference=dict(reference),
        locked=dict(locked or {}),
        package_dirs=tuple(Path(p) for p in package_dirs),
        notes=tuple(notes),
        velocity_limits=dict(velocity_limits or {}),
        acceleration_limits=dict(acceleration_limits or {}),
        mujoco_compatible=bool(mujoco_compatible),
    )
