"""Clearance plugins: ``clearance=bilateral`` (Pinocchio + coal distances) and ``none``.

``bilateral`` measures, per frame, the distance between every left-arm and every
right-arm collision geometry (``ArmSpec.collision_links``, from the robot's URDF) with
coal through Pinocchio. Where the closest pair is nearer than ``margin_m`` it moves the
arm joints by the smallest change that restores the margin to first order: with the
distance gradients g_k = n_kᵀ (J_p2 − J_p1) of the violating pairs (n the separation
direction, J the translational Jacobians of the two closest points, arm columns only),
Δq = Gᵀ (G Gᵀ + λI)⁻¹ (margin + slack − d), clipped to the joint limits and to a step
bound, repeated until the frame is clear or the iteration budget is spent (then the
frame is reported infeasible). Only the frames that violate the margin are touched, so
the retargeted pose is kept everywhere else.

Cost: a frame that clears the margin costs one C++ call (placements and every pair's
distance: ~20 µs on the Haier S01's primitives, ~110 µs on the G1's 25 pairs of mesh
hulls); the distance gradients (Jacobians and witness points, ~50× more) are
computed only for the violating pairs of the frames being adjusted.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from retarget_framework.errors import ConfigError, RobotDescriptionError
from retarget_framework.plugins import ConfigEntry
from retarget_framework.robot import RobotKinematics
from retarget_framework.stages.clearance import ClearanceAdjuster, ClearanceResult
from retarget_framework.types import SIDES, BoolArray, FloatArray, RobotTrajectory

DAMPING = 1e-6  # λ of the damped least-squares step [m^2/rad^2]
SLACK_M = 2e-3  # aim this far beyond the margin so one linearised step clears it [m]
MAX_STEP_RAD = 0.1  # largest joint change per iteration [rad]
GRADIENT_EPS = 1e-9  # below this a distance gradient norm is zero (no arm joint moves it)
# GJK stops at coal's default tolerance with witness points that are off by millimetres
# on cylinders, which makes n·(J_p2 - J_p1) disagree with the distance's true gradient
# by ~0.03 m/rad; at this tolerance they agree with finite differences to ~1e-6.
GJK_TOLERANCE = 1e-10
GJK_MAX_ITERATIONS = 1000


@dataclass
class BilateralClearanceConfig:
    """Schema of ``clearance=bilateral``.

    Attributes:
        margin_m: smallest allowed distance between left- and right-arm geometry [m].
        max_iterations: linearised steps per frame before a frame is called infeasible.
    """

    _target_: str = "retarget_plugins.stages.clearance.BilateralClearance"
    margin_m: float = 0.02
    max_iterations: int = 20


@dataclass
class NoClearanceConfig:
    _target_: str = "retarget_plugins.stages.clearance.NoClearance"


def _arm_collision_urdf(urdf_path: Path, links: set[str]) -> str | None:
    """The URDF's text with the collision geometry of every link but ``links`` removed, so
    only the arms' meshes are loaded (the G1's URDF holds 52 collision meshes; loading all
    took 2.2 s, the arms' 10 take 0.6 s). ``None`` (load the file as it is) where a kept
    mesh has a path relative to the URDF's directory, which a URDF read from text cannot
    resolve."""
    root = ET.parse(urdf_path).getroot()
    for link in root.findall("link"):
        keep = link.get("name") in links
        for collision in link.findall("collision"):
            if not keep:
                link.remove(collision)
                continue
            for mesh in collision.iter("mesh"):
                name = mesh.get("filename", "")
                if not (name.startswith(("package://", "file://")) or Path(name).is_absolute()):
                    return None
    return ET.tostring(root, encoding="unicode")


class _ArmGeometry:
    """The robot's cross-arm collision pairs in a Pinocchio geometry model."""

    def __init__(self, robot: RobotKinematics) -> None:
        import pinocchio as pin

        desc = robot.description
        arm_links = {link for arm in desc.arms for link in arm.collision_links}
        reduced = _arm_collision_urdf(Path(desc.urdf_path), arm_links)
        with warnings.catch_warnings():
            # Pinocchio warns when package dirs are passed for a model without meshes.
            warnings.simplefilter("ignore", UserWarning)
            if reduced is not None:
                self.model = pin.buildGeomFromUrdfString(
                    robot.model,
                    reduced,
                    pin.GeometryType.COLLISION,
                    package_dirs=[str(p) for p in desc.package_dirs],
                )
            else:
                self.model = pin.buildGeomFromUrdf(
                    robot.model,
                    str(desc.urdf_path),
                    pin.GeometryType.COLLISION,
                    [str(p) for p in desc.package_dirs],
                )
        frame_names = [f.name for f in robot.model.frames]
        by_link: dict[str, list[int]] = {}
        for i, geom in enumerate(self.model.geometryObjects):
            by_link.setdefault(frame_names[geom.parentFrame], []).append(i)
        sides = []
        for side, arm in zip(SIDES, desc.arms, strict=True):
            missing = [link for link in arm.collision_links if link not in by_link]
            if missing or not arm.collision_links:
                raise RobotDescriptionError(
                    f"robot {desc.name!r}: clearance needs collision geometry on the {side} "
                    f"arm's collision_links {list(arm.collision_links)}; links without "
                    f"geometry: {missing or 'none listed'}; links with geometry: "
                    f"{sorted(by_link)}"
                )
            sides.append([g for link in arm.collision_links for g in by_link[link]])
        for a in sides[0]:
            for b in sides[1]:
                self.model.addCollisionPair(pin.CollisionPair(a, b))
        # Meshes as their convex hulls: GJK on a hull is ~15x faster than on the triangle
        # mesh (the G1's 25 arm pairs: 0.11 instead of 38 ms a frame), the hull contains
        # the mesh (its distance is the conservative one), and it is what MuJoCo, the
        # validator, measures a mesh by.
        for i in sorted({g for side in sides for g in side}):
            shape = self.model.geometryObjects[i].geometry
            if hasattr(shape, "buildConvexHull"):
                shape.buildConvexHull(True, "Qt")
                self.model.geometryObjects[i].geometry = shape.convex
        self.data = pin.GeometryData(self.model)
        for request in self.data.distanceRequests:
            request.gjk_tolerance = GJK_TOLERANCE
            request.gjk_max_iterations = GJK_MAX_ITERATIONS
        self.pairs = [(p.first, p.second) for p in self.model.collisionPairs]


class BilateralClearance(ClearanceAdjuster):
    """Keeps the arms ``margin_m`` apart by minimal joint changes (module docstring)."""

    def __init__(self, margin_m: float = 0.02, max_iterations: int = 20) -> None:
        if not (np.isfinite(margin_m) and margin_m >= 0):
            raise ConfigError(f"clearance.margin_m must be a distance >= 0 [m], got {margin_m}")
        if int(max_iterations) != max_iterations or max_iterations < 1:
            raise ConfigError(
                f"clearance.max_iterations must be an integer >= 1, got {max_iterations}"
            )
        self.margin_m = float(margin_m)
        self.max_iterations = int(max_iterations)

    @staticmethod
    @functools.lru_cache(maxsize=4)
    def _geometry(robot: RobotKinematics) -> _ArmGeometry:
        return _ArmGeometry(robot)

    def pair_distances(self, robot: RobotKinematics, commands: FloatArray) -> FloatArray:
        """Per-pair distances (P,) [m] of one frame's commands, without gradients: the
        check every frame needs (~30 µs), where the gradients cost ~50× more."""
        import pinocchio as pin

        geo = self._geometry(robot)
        pin.updateGeometryPlacements(
            robot.model, robot.data, geo.model, geo.data, robot.configuration(commands)
        )
        pin.computeDistances(geo.model, geo.data)
        return np.fromiter(
            (res.min_distance for res in geo.data.distanceResults), float, len(geo.pairs)
        )

    def distances(
        self, robot: RobotKinematics, commands: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Per-pair distances (P,) [m] and their gradients (P, A) w.r.t. the arm commands."""
        d = self.pair_distances(robot, commands)
        return d, self._gradients(robot, commands, np.ones(d.shape, dtype=bool))

    def _gradients(
        self, robot: RobotKinematics, commands: FloatArray, pairs: BoolArray
    ) -> FloatArray:
        """(P, A) distance gradients of the ``pairs`` (P,) (other rows zero) from the
        witness points of the last :meth:`pair_distances` query, which must be of the same
        ``commands``: reusing that query (not repeating it) keeps coal's warm-started GJK
        on the same sequence of queries whether or not gradients are needed."""
        import pinocchio as pin

        geo = self._geometry(robot)
        pin.computeJointJacobians(robot.model, robot.data, robot.configuration(commands))
        grad = np.zeros((len(geo.pairs), robot.arm_dof))
        for k in np.flatnonzero(pairs).tolist():
            g1, g2 = geo.pairs[k]
            res = geo.data.distanceResults[k]
            p1, p2 = np.asarray(res.getNearestPoint1()), np.asarray(res.getNearestPoint2())
            n = p2 - p1
            norm = np.linalg.norm(n)
            # Touching or penetrating: the points coincide; coal's normal (o1 -> o2) says
            # which way separates them.
            n = n / norm if norm > 1e-9 else np.asarray(res.normal, dtype=np.float64)
            row = np.zeros(robot.model.nv)
            for sign, g, p in ((-1.0, g1, p1), (1.0, g2, p2)):
                joint = geo.model.geometryObjects[g].parentJoint
                J = pin.getJointJacobian(
                    robot.model, robot.data, joint, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
                )
                r = p - robot.data.oMi[joint].translation
                row += sign * (n @ (J[:3] - _cross_columns(r, J[3:])))  # v_p = v_o + ω × r
            grad[k] = row[robot.arm_v_index]
        return grad

    def adjust(self, trajectory: RobotTrajectory, robot: RobotKinematics) -> ClearanceResult:
        import pinocchio as pin

        T = trajectory.frames
        q = trajectory.q.copy()
        adjusted = np.zeros(T, dtype=bool)
        infeasible = np.zeros(T, dtype=bool)
        closest = np.empty(T)
        lower, upper = robot.arm_lower, robot.arm_upper
        A = robot.arm_dof
        geo = self._geometry(robot)
        configurations = _configurations(robot, q)  # (T, nq), vectorised over frames
        for t in range(T):
            # The common case in one C++ call (placements + every pair's distance): the
            # closest pair clears the margin, so the frame keeps its pose.
            nearest = pin.computeDistances(
                robot.model, robot.data, geo.model, geo.data, configurations[t]
            )
            d_min = geo.data.distanceResults[nearest].min_distance
            if d_min >= self.margin_m:
                closest[t] = d_min
                continue
            d = np.fromiter(
                (res.min_distance for res in geo.data.distanceResults), float, len(geo.pairs)
            )
            # The best iterate (largest closest distance) is kept: where the margin cannot
            # be reached (arms through each other, a local method's wrong turn), the frame
            # keeps the pose closest to clear instead of wherever the last step led.
            best_q, best_d = q[t].copy(), d.copy()
            for _ in range(self.max_iterations):
                violated = d < self.margin_m
                if not violated.any():
                    break
                # Gradients only where a step needs them: the violating pairs.
                grad = self._gradients(robot, q[t], violated)
                G, r = grad[violated], self.margin_m + SLACK_M - d[violated]
                usable = np.linalg.norm(G, axis=1) > GRADIENT_EPS
                if not usable.any():
                    break
                G, r = G[usable], r[usable]
                step = G.T @ np.linalg.solve(G @ G.T + DAMPING * np.eye(len(r)), r)
                step *= min(1.0, MAX_STEP_RAD / max(float(np.abs(step).max()), 1e-12))
                q[t, :A] = np.clip(q[t, :A] + step, lower, upper)
                adjusted[t] = True
                d = self.pair_distances(robot, q[t])
                if d.min() > best_d.min():
                    best_q, best_d = q[t].copy(), d.copy()
            if d.min() < best_d.min():
                q[t], d = best_q, best_d
                adjusted[t] = bool(np.any(q[t] != trajectory.q[t]))
            closest[t] = d.min()
            infeasible[t] = bool(d.min() < self.margin_m)
        notes = []
        if adjusted.any():
            notes.append(
                f"clearance: {int(adjusted.sum())} frame(s) adjusted to keep the arms "
                f"{self.margin_m * 1000:.0f} mm apart"
                + (f", {int(infeasible.sum())} still closer" if infeasible.any() else "")
            )
        return ClearanceResult(
            trajectory=dataclasses.replace(trajectory, q=q),
            adjusted=adjusted,
            infeasible=infeasible,
            min_distance_m=closest,
            notes=tuple(notes),
        )

    def __repr__(self) -> str:
        return f"BilateralClearance(margin_m={self.margin_m}, max_iterations={self.max_iterations})"


def _configurations(robot: RobotKinematics, commands: FloatArray) -> FloatArray:
    """(T, nq) :meth:`RobotKinematics.configuration` of every frame's commands (T, C) at
    once (the same assignments in the same order, so the same values)."""
    import pinocchio as pin

    q = np.tile(np.asarray(pin.neutral(robot.model), dtype=np.float64), (commands.shape[0], 1))
    for name, qi in robot.locked_q_index.items():
        q[:, qi] = robot.description.locked[name]
    q[:, robot.command_q_index] = commands
    for qi, qd, mimic in robot.mimic_q_index:
        q[:, qi] = mimic.multiplier * q[:, qd] + mimic.offset
    return q


def _cross_columns(r: FloatArray, w: FloatArray) -> FloatArray:
    """(3, n) r × w_j for every column w_j of ``w`` (3, n): ``np.cross(r, w.T).T`` with
    the same floating-point operations, without its per-call axis handling (the
    gradient's hot spot)."""
    return np.stack(
        [r[1] * w[2] - r[2] * w[1], r[2] * w[0] - r[0] * w[2], r[0] * w[1] - r[1] * w[0]]
    )


class NoClearance(ClearanceAdjuster):
    """Hands the trajectory on unchanged and measures nothing."""

    def adjust(self, trajectory: RobotTrajectory, robot: RobotKinematics) -> ClearanceResult:
        T = trajectory.frames
        return ClearanceResult(
            trajectory=trajectory,
            adjusted=np.zeros(T, dtype=bool),
            infeasible=np.zeros(T, dtype=bool),
            min_distance_m=np.full(T, np.nan),
        )


def config_entries() -> list[ConfigEntry]:
    return [
        ConfigEntry(
            "clearance",
            "bilateral",
            BilateralClearanceConfig,
            "keep left- and right-arm collision geometry a margin apart (Pinocchio + coal)",
        ),
        ConfigEntry("clearance", "none", NoClearanceConfig, "no cross-arm clearance check"),
    ]
