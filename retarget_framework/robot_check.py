"""``retarget-plugins check <robot>``: is a robot plugin complete and consistent?

A robot plugin is a URDF plus semantics (:class:`~retarget_framework.robot.RobotDescription`).
This module checks both the way the stages will use them, for any installed robot:

========================  ===============================================================
check                     what it verifies
========================  ===============================================================
``description``           the config entry instantiates; the URDF exists
``libraries``             Pinocchio and every plugin's kinematics library (the placo
                          solver's Placo; the MuJoCo validator's MuJoCo unless
                          ``mujoco_compatible=False``: hook ``retarget_framework_check_robot``)
                          load the URDF
``frames``                every named frame exists; at random configurations the three
                          libraries agree on its pose
``limits``                every command joint has finite limits, lower < upper, the same
                          in every library
``presets``               every preset (and the standard handshapes, directly or through
                          ``substitutes``) lies within the joint limits
``reference``             the reference pose lies within the limits; arms hang (wrist
                          below elbow below shoulder), left arm on the left; the palm
                          frames are right-handed rotations
``arm structure``         the wrist frame sits before the wrist joints (some arm joints
                          orient the palm without moving the wrist)
``kinematics``            :class:`~retarget_framework.robot.RobotKinematics` accepts it
``round trip <solver>``   targets read off random configurations are recovered (upper
                          arm, forearm, palm within :data:`ROUND_TRIP_TOL_DEG`)
========================  ===============================================================

Checks run independently where they can, so one report names every problem found.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from retarget_framework.errors import PluginError, RetargetError, choices
from retarget_framework.geometry import (
    angle_between_deg,
    arm_geometry,
    bilateral_relation,
    rotation_angle_deg,
)
from retarget_framework.robot import LIMIT_TOLERANCE_RAD, Robot, RobotKinematics
from retarget_framework.types import (
    FRAME_ROLES,
    LEFT,
    N_HANDS,
    RIGHT,
    SIDES,
    FloatArray,
    GeometricTargets,
)

STANDARD_HANDSHAPES = ("open", "fist", "one", "two", "three", "four", "thumb", "grasp")
FK_POSITION_TOL_M = 1e-6  # cross-library frame position agreement [m]
FK_ROTATION_TOL_RAD = 1e-6  # cross-library frame rotation agreement [rad]
LIMIT_AGREEMENT_TOL_RAD = 1e-9  # the libraries read the same URDF limits [rad]
ORTHONORMAL_TOL = 1e-9
FK_SAMPLES = 20  # random configurations for the cross-library FK comparison
ROUND_TRIP_FRAMES = 24  # random configurations the solver round trip recovers
ROUND_TRIP_TOL_DEG = 1.0  # recovered upper arm, forearm and palm [deg]
# Multi-start width of the round trip: uniform samples reach the far corners of a wide
# joint space (e.g. shoulder yaw at ±150°), where the default six candidates can settle
# in a local minimum.
ROUND_TRIP_CANDIDATES = 12
CHECK_SEED = 20261214


@dataclass(frozen=True)
class CheckResult:
    """One check's outcome; ``detail`` names the frame, joint or preset at fault."""

    name: str
    ok: bool
    detail: str


@dataclass
class CheckReport:
    robot: str
    results: list[CheckResult] = field(default_factory=list)
    round_trip_errors_deg: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return all(r.ok for r in self.results)

    def problems(self) -> list[CheckResult]:
        return [r for r in self.results if not r.ok]

    def text(self) -> str:
        lines = [f"robot {self.robot!r}:"]
        for r in self.results:
            lines.append(f"  {'PASS' if r.ok else 'FAIL'}  {r.name}: {r.detail}")
        verdict = "all checks passed" if self.ok else f"{len(self.problems())} check(s) failed"
        return "\n".join([*lines, verdict])


def load_robot(name: str) -> Robot:
    """Instantiate an installed robot from its registered config entry (``+robot=name``),
    or the robot a YAML description file describes (a path ending in ``.yaml``)."""
    from pathlib import Path

    if name.endswith((".yaml", ".yml")):
        from retarget_framework.robot_yaml import UrdfRobot

        if not Path(name).is_file():
            raise PluginError(f"robot file {name}: no such file")
        return UrdfRobot(name)
    return instantiate_entry("robot", name, {})


def installed_plugins_load() -> list[CheckResult]:
    """One failed check per installed plugin that failed to load (none if all loaded).

    The robot may pass on its own, but the installation it was checked in is broken: a
    run that needs that plugin fails, and every run warns. So the check fails too.
    """
    from retarget_framework.plugins import broken_plugins

    return [
        CheckResult("plugins", False, f"{b.describe()}; fix or uninstall {b.distribution!r}")
        for b in broken_plugins()
    ]


def instantiate_entry(group: str, name: str, overrides: dict[str, Any]) -> Any:
    """The plugin the installed config entry ``group/name`` builds, with ``overrides`` of
    its options: :class:`PluginError` naming the installed alternatives if there is no
    such entry, or the options it still needs; a constructor's own
    :class:`RetargetError` as it is."""
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    from retarget_framework.plugins import broken_note, registered_entries

    entries = {r.entry.name: r.entry for r in registered_entries() if r.entry.group == group}
    if name not in entries:
        message = f"no {group} {name!r} is installed; installed {group}s: {choices(entries)}"
        if note := broken_note():
            message += f"; {note}"
        raise PluginError(message)
    cfg = OmegaConf.merge(OmegaConf.structured(entries[name].node), overrides)
    missing = sorted(str(k) for k in OmegaConf.missing_keys(cfg))
    if missing:
        needs = ", ".join(f"{group}.{k}=<value>" for k in missing)
        hint = " (check a robot file directly: retarget-plugins check my_robot.yaml)"
        raise PluginError(f"{group} {name!r} needs {needs}" + (hint if group == "robot" else ""))
    try:
        return instantiate(cfg, _convert_="all")
    except RetargetError:
        raise
    except Exception as exc:  # Hydra wraps constructor errors
        if isinstance(exc.__cause__, RetargetError):
            raise exc.__cause__ from exc
        raise PluginError(f"cannot build {group} {name!r}: {exc}") from exc


# -- the libraries --------------------------------------------------------------------------
class KinematicsLibrary(ABC):
    """A library a plugin runs robots in (Placo for the placo solver, MuJoCo for the
    validator), loaded with a robot's URDF so the check can compare it with Pinocchio.
    Plugins return their subclass from the ``retarget_framework_check_robot`` hook."""

    name: ClassVar[str]  # shown in the check's report ("Placo")

    @abstractmethod
    def __init__(self, urdf: str) -> None:
        """Load the URDF; raise with the library's own message if it cannot."""

    @abstractmethod
    def poses(
        self, joint_values: Mapping[str, float], frames: Sequence[str]
    ) -> dict[str, FloatArray]:
        """Frame name -> (4, 4) pose in the robot's base at the given joint values (every
        1-DoF joint of the URDF, mimic joints included)."""

    def limits(self, joints: Sequence[str]) -> dict[str, tuple[float, float]]:
        """Joint -> (lower, upper) [rad] as the library enforces them, for the ``joints``
        it limits (default: it reads none of its own)."""
        return {}


class _Libraries:
    """The robot's URDF in Pinocchio (the framework's model) and in every installed
    plugin's kinematics library."""

    def __init__(self, urdf: str, description: Any) -> None:
        import pinocchio as pin

        from retarget_framework.plugins import plugin_manager

        self.pin_model = pin.buildModelFromUrdf(urdf)
        self.pin_data = self.pin_model.createData()
        self.libraries: list[KinematicsLibrary] = []
        self.errors: dict[str, str] = {}
        found = plugin_manager().hook.retarget_framework_check_robot(description=description)
        for cls in sorted((c for c in found if c is not None), key=lambda c: c.name):
            try:
                self.libraries.append(cls(urdf))
            except Exception as exc:  # report which library failed and why
                self.errors[cls.name] = str(exc)

    def joint_values(self, q: FloatArray) -> dict[str, float]:
        model = self.pin_model
        return {
            model.names[j]: float(q[model.idx_qs[j]])
            for j in range(1, model.njoints)
            if model.nqs[j] == 1
        }

    def poses(self, q: FloatArray, frames: Sequence[str]) -> dict[str, dict[str, FloatArray]]:
        """Library -> frame -> (4, 4) pose in the base, at Pinocchio configuration q."""
        import pinocchio as pin

        pin.framesForwardKinematics(self.pin_model, self.pin_data, q)
        out = {
            "Pinocchio": {
                f: self.pin_data.oMf[self.pin_model.getFrameId(f)].homogeneous.copy()
                for f in frames
            }
        }
        values = self.joint_values(q)
        for library in self.libraries:
            out[library.name] = library.poses(values, frames)
        return out


def _rotation_angle(Ra: FloatArray, Rb: FloatArray) -> float:
    return float(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1.0) / 2.0, -1.0, 1.0)))


# -- checks ---------------------------------------------------------------------------------
def check_robot(
    robot: Robot,
    *,
    solvers: Sequence[str] | None = None,
    fk_samples: int = FK_SAMPLES,
    round_trip_frames: int = ROUND_TRIP_FRAMES,
    seed: int = CHECK_SEED,
) -> CheckReport:
    """Run every check on ``robot``; ``solvers`` defaults to every installed IK solver."""
    rng = np.random.default_rng(seed)
    try:
        description = robot.description()
    except RetargetError as exc:
        return CheckReport(repr(robot), [CheckResult("description", False, str(exc))])
    report = CheckReport(description.name)
    add = report.results.append
    urdf = description.urdf_path
    if not urdf.is_file():
        add(CheckResult("description", False, f"URDF not found at {urdf}"))
        return report
    add(CheckResult("description", True, f"URDF {urdf}"))
    try:
        libs = _Libraries(str(urdf), description)
    except Exception as exc:
        add(CheckResult("libraries", False, f"Pinocchio cannot load {urdf}: {exc}"))
        return report
    if libs.errors:
        failed = "; ".join(f"{lib} cannot load {urdf.name}: {e}" for lib, e in libs.errors.items())
        add(CheckResult("libraries", False, failed))
    else:
        loaded = ", ".join(["Pinocchio", *(library.name for library in libs.libraries)])
        add(CheckResult("libraries", True, f"{loaded} load {urdf.name}"))
    model = libs.pin_model

    frames_ok = _check_frames_exist(description, model, add)
    limits = _check_limits(description, libs, add)
    if limits is not None:
        _check_presets(description, model, limits, add)
    try:
        kin = robot.kinematics
    except RetargetError as exc:
        add(CheckResult("kinematics", False, str(exc)))
        return report
    add(CheckResult("kinematics", True, f"{kin.n_commands} commands, {kin.arm_dof} arm joints"))
    if frames_ok:
        _check_frame_agreement(kin, libs, rng, fk_samples, add)
    _check_reference(kin, add)
    _check_arm_structure(kin, add)
    if solvers is None:
        from retarget_framework.plugins import options

        solvers = options("solver")
    for solver in solvers:
        _check_round_trip(kin, solver, round_trip_frames, seed, report)
    return report


Add = Callable[[CheckResult], None]


def _check_frames_exist(description: Any, model: Any, add: Add) -> bool:
    names = {f.name for f in model.frames}
    missing = [
        f"{side} {role} frame {getattr(arm, f'{role}_frame')!r}"
        for side, arm in zip(SIDES, description.arms, strict=True)
        for role in FRAME_ROLES
        if getattr(arm, f"{role}_frame") not in names
    ]
    links = {f.name for f in model.frames}
    missing += [
        f"{side} collision link {link!r}"
        for side, arm in zip(SIDES, description.arms, strict=True)
        for link in arm.collision_links
        if link not in links
    ]
    if missing:
        add(
            CheckResult(
                "frames",
                False,
                f"not in {description.urdf_path.name}: " + ", ".join(missing) + "; add them to "
                "the URDF (a fixed joint and a link per frame) or fix the names",
            )
        )
        return False
    return True


def _check_limits(
    description: Any, libs: _Libraries, add: Add
) -> dict[str, tuple[float, float]] | None:
    model = libs.pin_model
    joints = [j for arm in description.arms for j in arm.joints]
    joints += [c for hand in description.hands for c in hand.channels]
    joints += list(description.locked)
    names = list(model.names)
    unknown = [j for j in joints if j not in names]
    if unknown:
        add(CheckResult("limits", False, f"joints not in the URDF: {unknown}"))
        return None
    limits: dict[str, tuple[float, float]] = {}
    problems = []
    for j in joints:
        jid = model.getJointId(j)
        if model.nqs[jid] != 1:
            problems.append(f"{j!r} has {model.nqs[jid]} position coordinates, expected 1")
            continue
        qi = model.idx_qs[jid]
        lo, hi = float(model.lowerPositionLimit[qi]), float(model.upperPositionLimit[qi])
        limits[j] = (lo, hi)
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            problems.append(f"{j!r} has limits [{lo}, {hi}]")
    for library in libs.libraries:
        for j, (lo_lib, hi_lib) in library.limits(list(limits)).items():
            lo, hi = limits[j]
            if (
                abs(lo_lib - lo) > LIMIT_AGREEMENT_TOL_RAD
                or abs(hi_lib - hi) > LIMIT_AGREEMENT_TOL_RAD
            ):
                read = f"({lo_lib}, {hi_lib})"
                problems.append(f"{library.name} reads {j!r} limits {read}, Pinocchio ({lo}, {hi})")
    if problems:
        add(CheckResult("limits", False, "; ".join(problems)))
    else:
        add(CheckResult("limits", True, f"{len(limits)} joints with finite limits"))
    return limits


def _check_presets(
    description: Any, model: Any, limits: dict[str, tuple[float, float]], add: Add
) -> None:
    problems = []
    for side, hand in zip(SIDES, description.hands, strict=True):
        known = set(hand.presets) | set(hand.substitutes)
        missing = [s for s in STANDARD_HANDSHAPES if s not in known]
        if missing:
            problems.append(f"{side} hand has no preset or substitute for {missing}")
        for state, target in hand.substitutes.items():
            if target not in hand.presets:
                problems.append(f"{side} substitute {state!r} -> {target!r} names no preset")
        if hand.reference_state not in hand.presets:
            problems.append(f"{side} reference_state {hand.reference_state!r} is not a preset")
        for state, values in hand.presets.items():
            if len(values) != len(hand.channels):
                problems.append(
                    f"{side} preset {state!r} has {len(values)} values for "
                    f"{len(hand.channels)} channels"
                )
                continue
            for channel, value in zip(hand.channels, values, strict=True):
                lo, hi = limits[channel]
                if not lo - LIMIT_TOLERANCE_RAD <= value <= hi + LIMIT_TOLERANCE_RAD:
                    problems.append(
                        f"{side} preset {state!r}: {channel}={value:.4f} not in "
                        f"[{lo:.4f}, {hi:.4f}]"
                    )
    if problems:
        add(CheckResult("presets", False, "; ".join(problems)))
    else:
        n = sum(len(h.presets) for h in description.hands)
        subs = sorted({f"{k}->{v}" for h in description.hands for k, v in h.substitutes.items()})
        extra = f"; substitutes {', '.join(subs)}" if subs else ""
        add(CheckResult("presets", True, f"{n} presets within limits{extra}"))


def _check_frame_agreement(
    kin: RobotKinematics, libs: _Libraries, rng: np.random.Generator, samples: int, add: Add
) -> None:
    frames = [getattr(arm, f"{role}_frame") for arm in kin.description.arms for role in FRAME_ROLES]
    worst: dict[str, tuple[float, float, str]] = {}
    for commands in rng.uniform(kin.lower, kin.upper, size=(samples, kin.n_commands)):
        poses = libs.poses(kin.configuration(commands), frames)
        ref = poses["Pinocchio"]
        for lib, got in poses.items():
            for f in frames:
                dp = float(np.linalg.norm(got[f][:3, 3] - ref[f][:3, 3]))
                dr = _rotation_angle(got[f][:3, :3], ref[f][:3, :3])
                if lib not in worst or max(dp, dr) > max(worst[lib][:2]):
                    worst[lib] = (dp, dr, f)
    bad = [
        f"{lib} disagrees with Pinocchio on {f!r} by {dp:.2e} m, {dr:.2e} rad"
        for lib, (dp, dr, f) in worst.items()
        if dp > FK_POSITION_TOL_M or dr > FK_ROTATION_TOL_RAD
    ]
    libs_compared = ", ".join(lib for lib in worst if lib != "Pinocchio")
    if bad:
        add(CheckResult("frames", False, "; ".join(bad)))
    else:
        add(
            CheckResult(
                "frames",
                True,
                f"{len(frames)} named frames agree ({libs_compared} vs Pinocchio) at "
                f"{samples} random configurations",
            )
        )


def _check_reference(kin: RobotKinematics, add: Add) -> None:
    f = kin.reference_features
    problems = []
    for side in range(N_HANDS):
        if not f.wrist[side, 2] < f.elbow[side, 2] < f.shoulder[side, 2]:
            problems.append(f"{SIDES[side]} arm does not hang (wrist < elbow < shoulder height)")
        R = f.palm_rotation[side]
        if not (
            np.allclose(R.T @ R, np.eye(3), atol=ORTHONORMAL_TOL)
            and abs(np.linalg.det(R) - 1.0) < ORTHONORMAL_TOL
        ):
            problems.append(f"{SIDES[side]} palm frame is not a rotation")
    if not f.shoulder[LEFT, 1] > f.shoulder[RIGHT, 1]:
        problems.append("the left shoulder is not on the robot's left (+y)")
    if problems:
        add(CheckResult("reference", False, "; ".join(problems)))
    else:
        add(
            CheckResult(
                "reference",
                True,
                f"within limits, arms hang, shoulder width {kin.shoulder_width:.3f} m",
            )
        )


def _check_arm_structure(kin: RobotKinematics, add: Add) -> None:
    from retarget_framework.objective import FrameObjective
    from retarget_framework.objective_terms import ObjectiveWeights

    proximal = FrameObjective(kin, ObjectiveWeights()).proximal
    problems = []
    for side in range(N_HANDS):
        p = proximal[kin.arm_slice(side)]
        arm = kin.description.arms[side]
        if p.all():
            problems.append(
                f"every {SIDES[side]} arm joint moves wrist frame {arm.wrist_frame!r}: put it on "
                "the forearm before the wrist joints, or the palm cannot be oriented separately"
            )
        elif not p.any():
            problems.append(f"no {SIDES[side]} arm joint moves wrist frame {arm.wrist_frame!r}")
    if problems:
        add(CheckResult("arm structure", False, "; ".join(problems)))
    else:
        split = [int(proximal[kin.arm_slice(s)].sum()) for s in range(N_HANDS)]
        add(
            CheckResult(
                "arm structure",
                True,
                f"{split[0]}+{kin.arm_dof_per_side[0] - split[0]} (position + palm) joints per arm",
            )
        )


def round_trip_targets(
    kin: RobotKinematics, frames: int, seed: int
) -> tuple[FloatArray, GeometricTargets]:
    """Arm configurations (T, A) sampled uniformly within the limits, and the targets
    read off them by forward kinematics; the objective is zero at the samples.

    The bilateral relation is normalised by the robot's reference shoulder width, as the
    objective does (a robot's shoulder frames may move with its arms).
    """
    rng = np.random.default_rng(seed)
    q = rng.uniform(kin.arm_lower, kin.arm_upper, size=(frames, kin.arm_dof))
    feats = kin.features_batch(q)
    geo = arm_geometry(feats.shoulder, feats.elbow, feats.wrist)
    shoulders = np.broadcast_to(kin.reference_features.shoulder, feats.shoulder.shape)
    relation = bilateral_relation(shoulders, feats.wrist).relation
    targets = GeometricTargets(
        sequence="round_trip",
        fps=30.0,
        active=np.ones((frames, N_HANDS), dtype=bool),
        palm_rotation_robot=feats.palm_rotation,
        upper_arm_dir_robot=geo.upper_arm,
        forearm_dir_robot=geo.forearm,
        elbow_flexion_rad=geo.flexion_rad,
        elbow_bend_dir_robot=geo.bend_dir,
        elbow_bend_weight=geo.bend_weight,
        wrist_relation=relation,
        bilateral_weight=np.ones(frames),
    )
    return q, targets


def round_trip_errors_deg(
    kin: RobotKinematics, q_true: FloatArray, q_solved: FloatArray
) -> dict[str, FloatArray]:
    """(T, H) upper-arm, forearm and palm angle errors of q_solved against q_true [deg]."""
    want, got = kin.features_batch(q_true), kin.features_batch(q_solved)
    gw = arm_geometry(want.shoulder, want.elbow, want.wrist)
    gg = arm_geometry(got.shoulder, got.elbow, got.wrist)
    return {
        "upper_arm": angle_between_deg(gg.upper_arm, gw.upper_arm),
        "forearm": angle_between_deg(gg.forearm, gw.forearm),
        "palm": rotation_angle_deg(got.palm_rotation, want.palm_rotation),
    }


def _check_round_trip(
    kin: RobotKinematics, solver_name: str, frames: int, seed: int, report: CheckReport
) -> None:
    name = f"round trip {solver_name}"
    try:
        solver = instantiate_entry("solver", solver_name, {"candidates": ROUND_TRIP_CANDIDATES})
        q_true, targets = round_trip_targets(kin, frames, seed)
        start = time.perf_counter()
        result = solver.solve(targets, kin)
        seconds = time.perf_counter() - start
    except RetargetError as exc:
        report.results.append(CheckResult(name, False, str(exc)))
        return
    errors = round_trip_errors_deg(kin, q_true, result.q_arms)
    report.round_trip_errors_deg[solver_name] = {
        **{f"{k}_max": float(v.max()) for k, v in errors.items()},
        **{f"{k}_mean": float(v.mean()) for k, v in errors.items()},
    }
    q = result.q_arms
    in_limits = bool(
        np.all(np.isfinite(q))
        and np.all(q >= kin.arm_lower - LIMIT_TOLERANCE_RAD)
        and np.all(q <= kin.arm_upper + LIMIT_TOLERANCE_RAD)
    )
    worst = {k: float(v.max()) for k, v in errors.items()}
    summary = ", ".join(f"{k} max {v:.3f}°" for k, v in worst.items())
    bad_frames = np.flatnonzero(
        np.max(np.stack([v.max(axis=1) for v in errors.values()]), axis=0) > ROUND_TRIP_TOL_DEG
    )
    ok = in_limits and bad_frames.size == 0
    detail = f"{frames} random configurations in {seconds:.1f} s: {summary}"
    if bad_frames.size:
        detail += f"; frames over {ROUND_TRIP_TOL_DEG}°: {bad_frames.tolist()}"
    if not in_limits:
        detail += "; the solution leaves the joint limits"
    report.results.append(CheckResult(name, ok, detail))
