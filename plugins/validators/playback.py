"""``mujoco_playback``: kinematic joint-state playback of a trajectory in MuJoCo.

The paper validates every trajectory by kinematic playback (Isaac there, MuJoCo here):
the commands are written into the simulator's joint state frame by frame (no dynamics,
no controller), and the simulator's own model is the judge. Per trajectory:

- ``validation.finite``: 1.0 when every joint state and every body pose is finite;
- ``validation.joint_limit_violations``: (frame, joint) entries outside MuJoCo's
  ``jnt_range`` by more than :data:`LIMIT_SLACK_RAD`, coupled (mimic) joints included;
- ``validation.min_clearance_m``: the smallest distance over the sequence between any
  left-arm and any right-arm collision geometry (links of ``ArmSpec.collision_links``);
- ``validation.clearance_ok_fraction``: fraction of frames whose cross-arm distance is at
  least ``margin_m``; ``validation.clearance_violations``: the number of frames that are
  not (by default ``margin_m`` is the clearance stage's ``clearance.margin_m``, so the
  stage and the judge use one margin);
- ``validation.playback_velocity_violations``: (interval, command) pairs whose played-back
  joint state moves faster than the URDF velocity limit (the engine's own
  ``validation.velocity_violations`` counts the commands; this counts what MuJoCo holds).

With ``strict=True`` a run whose written trajectory violates clearance, velocity or
position limits exits non-zero (after writing its results).

MuJoCo turns URDF ``<mimic>`` couplings into equality constraints, which only dynamics
would enforce; for kinematic playback the coupled joints are set from
:meth:`RobotKinematics.configuration`, the same map every other stage uses.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from retarget_framework.errors import ConfigError, RobotDescriptionError, choices
from retarget_framework.metrics_temporal import VELOCITY_SLACK
from retarget_framework.plugins import ConfigEntry
from retarget_framework.ranges import between, ranges
from retarget_framework.robot import RobotKinematics
from retarget_framework.robot_check import KinematicsLibrary
from retarget_framework.stages.validator import Validator
from retarget_framework.types import SIDES, FloatArray, RobotTrajectory

LIMIT_SLACK_RAD = 1e-6  # [rad] float slack of MuJoCo's float64 ranges vs. the URDF text
DISTANCE_CUTOFF_M = 10.0  # [m] mj_geomDistance search radius; far beyond any arm span


@ranges(
    margin_m=between(0.0, 0.5, "a gap between the arms [m]"),
)
@dataclass
class MujocoPlaybackConfig:
    """Schema of ``validator=mujoco_playback``.

    Attributes:
        margin_m: cross-arm clearance a frame needs to count as clear [m]; by default the
            clearance stage's ``clearance.margin_m`` (0.02 m when ``clearance=none``).
        strict: exit non-zero when the written trajectory is unsafe (clearance, velocity
            or position limits violated).
    """

    _target_: str = "retarget_plugins.validators.playback.MujocoPlayback"
    margin_m: float = "${oc.select:clearance.margin_m,0.02}"  # type: ignore[assignment]
    strict: bool = False


@dataclass(frozen=True)
class PlaybackModel:
    """A loaded MuJoCo model and the maps from a Pinocchio configuration into it."""

    model: object  # mujoco.MjModel
    qpos_index: np.ndarray  # (n,) MuJoCo qpos addresses of the 1-DoF joints
    pin_q_index: np.ndarray  # (n,) the same joints' Pinocchio configuration indices
    limited: np.ndarray  # (n,) bool: joint has a range
    lower: FloatArray  # (n,) [rad]
    upper: FloatArray  # (n,) [rad]
    arm_geoms: tuple[tuple[int, ...], tuple[int, ...]]  # collision geoms per side


@functools.lru_cache(maxsize=8)
def _load(urdf_path: str, pin_joints: tuple[tuple[str, int], ...], links: tuple) -> PlaybackModel:
    import mujoco

    try:
        model = mujoco.MjModel.from_xml_path(urdf_path)
    except ValueError as exc:
        raise RobotDescriptionError(
            f"validator mujoco_playback: MuJoCo cannot load {urdf_path}: {exc}; "
            "deselect the validator with ~validator if the robot has no MuJoCo model"
        ) from exc
    pin_index = dict(pin_joints)
    hinge_or_slide = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    qpos, pin_q, limited, lower, upper = [], [], [], [], []
    for j in range(model.njnt):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        if int(model.jnt_type[j]) not in hinge_or_slide:
            continue
        if name not in pin_index:
            raise RobotDescriptionError(
                f"validator mujoco_playback: MuJoCo joint {name!r} of {urdf_path} has no "
                f"Pinocchio counterpart; Pinocchio joints: {choices(pin_index)}"
            )
        qpos.append(int(model.jnt_qposadr[j]))
        pin_q.append(pin_index[name])
        limited.append(bool(model.jnt_limited[j]))
        lower.append(float(model.jnt_range[j, 0]))
        upper.append(float(model.jnt_range[j, 1]))
    body_names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(model.nbody)]
    arm_geoms = []
    for side, side_links in zip(SIDES, links, strict=True):
        missing = [link for link in side_links if link not in body_names]
        if missing:
            raise RobotDescriptionError(
                f"validator mujoco_playback: {side} collision links {missing} are not bodies "
                f"of {urdf_path}; bodies: {choices(body_names)}"
            )
        bodies = {body_names.index(link) for link in side_links}
        # Collision geometry only: MuJoCo keeps URDF visuals as geoms with contype 0.
        geoms = tuple(
            g
            for g in range(model.ngeom)
            if int(model.geom_bodyid[g]) in bodies
            and (int(model.geom_contype[g]) or int(model.geom_conaffinity[g]))
        )
        if not geoms:
            raise RobotDescriptionError(
                f"validator mujoco_playback: the {side} arm's links {list(side_links)} have no "
                f"collision geometry in {urdf_path}"
            )
        arm_geoms.append(geoms)
    return PlaybackModel(
        model=model,
        qpos_index=np.array(qpos, dtype=np.int64),
        pin_q_index=np.array(pin_q, dtype=np.int64),
        limited=np.array(limited, dtype=bool),
        lower=np.array(lower),
        upper=np.array(upper),
        arm_geoms=(arm_geoms[0], arm_geoms[1]),
    )


def playback_model(robot: RobotKinematics) -> PlaybackModel:
    """The robot's URDF loaded by MuJoCo, with the maps from a Pinocchio configuration
    into it (loaded once per robot and process); the model the validator plays back in."""
    description = robot.description
    if not description.mujoco_compatible:
        raise RobotDescriptionError(
            f"robot {description.name!r} declares no MuJoCo model; deselect the "
            "validator with ~validator"
        )
    pin_joints = tuple(
        (name, int(robot.model.idx_qs[jid]))
        for jid, name in enumerate(robot.model.names)
        if jid > 0 and robot.model.nqs[jid] == 1
    )
    links = tuple(arm.collision_links for arm in description.arms)
    return _load(str(Path(description.urdf_path).resolve()), pin_joints, links)


@dataclass(frozen=True)
class _Playback:
    """Per-frame playback results: (T,) each."""

    finite: np.ndarray  # bool: joint states and body poses finite
    limit_violations: np.ndarray  # int: joints outside their MuJoCo range
    clearance_m: FloatArray  # min left/right arm geometry distance [m]; NaN if not played
    commanded_q: FloatArray  # (T, C) the commanded joints' played-back states [rad]


class MujocoPlayback(Validator):
    """Plays a trajectory back kinematically in MuJoCo; see the module docstring."""

    def __init__(self, margin_m: float = 0.02, strict: bool = False) -> None:
        if not (np.isfinite(margin_m) and margin_m >= 0):
            raise ConfigError(f"validator.margin_m must be a number >= 0 [m], got {margin_m}")
        self.margin_m = float(margin_m)
        self.strict = bool(strict)

    def playback(self, trajectory: RobotTrajectory, robot: RobotKinematics) -> _Playback:
        """Per-frame results of playing ``trajectory`` back (see :class:`_Playback`)."""
        import mujoco

        if trajectory.names != robot.command_names:
            raise ConfigError(
                f"validator mujoco_playback: trajectory {trajectory.sequence!r} has commands "
                f"{list(trajectory.names)[:4]}..., the robot {robot.description.name!r} expects "
                f"{list(robot.command_names)[:4]}... (in that order)"
            )
        pm = playback_model(robot)
        model = pm.model
        data = mujoco.MjData(model)
        T = trajectory.frames
        finite = np.ones(T, dtype=bool)
        violations = np.zeros(T, dtype=np.int64)
        clearance = np.full(T, np.nan)
        commanded = np.full((T, robot.n_commands), np.nan)
        pin_to_qpos = dict(zip(pm.pin_q_index.tolist(), pm.qpos_index.tolist(), strict=True))
        command_qpos = [pin_to_qpos.get(int(i), -1) for i in robot.command_q_index]
        for t in range(T):
            joint_q = robot.configuration(trajectory.q[t])[pm.pin_q_index]  # (n,) [rad]
            if not np.all(np.isfinite(joint_q)):
                finite[t] = False
                continue
            data.qpos[pm.qpos_index] = joint_q
            mujoco.mj_kinematics(model, data)
            if not (np.all(np.isfinite(data.xpos)) and np.all(np.isfinite(data.xmat))):
                finite[t] = False
                continue
            outside = pm.limited & (
                (joint_q < pm.lower - LIMIT_SLACK_RAD) | (joint_q > pm.upper + LIMIT_SLACK_RAD)
            )
            violations[t] = int(np.count_nonzero(outside))
            commanded[t] = [data.qpos[i] if i >= 0 else np.nan for i in command_qpos]
            clearance[t] = min(
                mujoco.mj_geomDistance(model, data, gl, gr, DISTANCE_CUTOFF_M, None)
                for gl in pm.arm_geoms[0]
                for gr in pm.arm_geoms[1]
            )
        return _Playback(
            finite=finite,
            limit_violations=violations,
            clearance_m=clearance,
            commanded_q=commanded,
        )

    def validate(self, trajectory: RobotTrajectory, robot: RobotKinematics) -> dict[str, float]:
        result = self.playback(trajectory, robot)
        played = np.isfinite(result.clearance_m)
        clear = played & (np.nan_to_num(result.clearance_m) >= self.margin_m)
        velocity = np.abs(np.diff(result.commanded_q, axis=0)) / np.diff(trajectory.t)[:, None]
        return {
            "validation.clearance_violations": int(np.count_nonzero(~clear)),
            "validation.playback_velocity_violations": int(
                np.count_nonzero(velocity > robot.velocity_limit * (1 + VELOCITY_SLACK))
            ),
            "validation.finite": 1.0 if bool(result.finite.all()) else 0.0,
            "validation.joint_limit_violations": int(result.limit_violations.sum()),
            # A frame that could not be played back is not clear.
            "validation.clearance_ok_fraction": float(np.mean(clear))
            if trajectory.frames
            else float("nan"),
            "validation.min_clearance_m": float(result.clearance_m[played].min())
            if played.any()
            else float("nan"),
        }

    def __repr__(self) -> str:
        return f"MujocoPlayback(margin_m={self.margin_m}, strict={self.strict})"


def config_entries() -> list[ConfigEntry]:
    return [
        ConfigEntry(
            "validator",
            "mujoco_playback",
            MujocoPlaybackConfig,
            "kinematic MuJoCo playback: finite states, joint-limit violations, cross-arm clearance",
        )
    ]


class MujocoLibrary(KinematicsLibrary):
    """MuJoCo for ``retarget-plugins check``: the URDF as the validator plays it back
    (kinematics only: joint equalities are not applied, so mimic joints take the values
    given)."""

    name = "MuJoCo"

    def __init__(self, urdf: str) -> None:
        import mujoco

        self._mujoco = mujoco
        self.model = mujoco.MjModel.from_xml_path(urdf)
        self.data = mujoco.MjData(self.model)

    def poses(
        self, joint_values: Mapping[str, float], frames: Sequence[str]
    ) -> dict[str, FloatArray]:
        model, data = self.model, self.data
        for name, value in joint_values.items():
            data.qpos[model.joint(name).qposadr[0]] = value
        self._mujoco.mj_kinematics(model, data)
        poses = {}
        for f in frames:
            T = np.eye(4)
            body = data.body(f)
            T[:3, :3] = np.asarray(body.xmat).reshape(3, 3)
            T[:3, 3] = body.xpos
            poses[f] = T
        return poses

    def limits(self, joints: Sequence[str]) -> dict[str, tuple[float, float]]:
        out = {}
        for j in joints:
            jid = self.model.joint(j).id
            if bool(self.model.jnt_limited[jid]):
                lo, hi = self.model.jnt_range[jid]
                out[j] = (float(lo), float(hi))
        return out
