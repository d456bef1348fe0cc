"""Clearance plugins: ``clearance=bilateral`` (Pinocchio + coal distances) and ``none``.

``bilateral`` measures, per frame, the distance between every left-arm and every
right-arm collision geometry (``ArmSpec.collision_links``, from the robot's URDF) with
coal through Pinocchio. Where frames are nearer than ``margin_m``, it repairs the
*trajectory*, not each frame on its own: the violating frames and ``ramp_s`` of their
neighbours on each side form a window, and the window's arm commands move by the
correction x (n, A) that solves

    min  Σ_t |x_t|² + μ Σ_t |x_{t+1} − x_t|²      (μ = (ramp_s · fps)²)
    s.t. d_kt + g_kt · (x_t − x̄_t) ≥ margin + slack   for the pairs k near the margin,
         lower ≤ q_t + x_t ≤ upper,

a quadratic programme linearised at the current correction x̄ (the distance gradients
g_kt = n_ktᵀ (J_p2 − J_p1) of coal's witness points, arm columns only), solved exactly in
its dual (a non-negative least-squares problem over the active pairs), then
re-linearised until the window is clear or the iteration budget is spent (sequential
quadratic programming with a trust region on the joint change, which doubles after a
cut-short step that improved the window and halves after one that did not). The
smoothness term is the point: a frame-by-frame repair pushes neighbouring frames to
unrelated poses (on the G1's ``asl_house`` the P95 joint step went from 5 to 13°/frame),
while this correction rises and decays over ``ramp_s`` so the velocity limits that follow
barely touch it. Frames outside the windows keep their pose exactly.

Cost: a frame that clears the margin costs one C++ call (placements, an AABB test per
pair and, behind it, coal's collision query with the margin as its security margin),
and reports the margin as its closest distance, a lower bound; the exact distances,
several times dearer, are queried only for frames nearer than the margin, and the
distance gradients (Jacobians and witness points) only for the active pairs of the
frames in a window. ``benchmarks/clearance.py`` measures each cost per robot.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import logging
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from retarget_framework.errors import ConfigError, RetargetError, RobotDescriptionError
from retarget_framework.io import atomic_path, user_cache_dir
from retarget_framework.plugins import ConfigEntry
from retarget_framework.ranges import at_least, between, ranges
from retarget_framework.robot import RobotKinematics
from retarget_framework.stages.clearance import ClearanceAdjuster, ClearanceResult
from retarget_framework.types import SIDES, BoolArray, FloatArray, IntArray, RobotTrajectory

SLACK_M = 2e-3  # aim this far beyond the margin so one linearised step clears it [m]
ACTIVE_BAND_M = 0.01  # pairs this close to the margin enter the linearisation [m]
# ... but at most this many of a frame, the nearest: neighbouring links' hulls near one
# contact give nearly parallel rows, which make the dual ill-conditioned and its NNLS
# slow (on the G1's ``crossed`` workload of benchmarks/clearance.py, solved this way
# alone, the capped dual is several times faster and leaves fewer frames closer than the
# margin; "Measured" there). A pair left out and still too close enters at the next
# re-linearisation, where it is among the nearest; a window this does not clear is
# solved again with every pair (as the demo's high_camera_work needs on the G1), so the
# saving is where the nearest pairs suffice.
MAX_PAIRS_PER_FRAME = 3
MAX_STEP_RAD = 0.15  # trust region: largest joint change of a first SQP step [rad]
MAX_RADIUS_RAD = 0.3  # ... which grows up to this after steps that worked [rad]
MIN_RADIUS_RAD = 0.04  # ... and shrinks down to this after steps that did not [rad]
GRADIENT_EPS = 1e-9  # below this a distance gradient norm is zero (no arm joint moves it)
RAMP_REACH = 3.0  # a window extends this many ramp lengths beyond its violating frames
DUAL_REGULARISATION = 1e-10  # relative ridge on the dual's Hessian (redundant pairs)
# GJK stops at coal's default tolerance with witness points that are off by millimetres
# on cylinders, which makes n·(J_p2 - J_p1) disagree with the distance's true gradient
# by ~0.03 m/rad; at this tolerance they agree with finite differences to ~1e-6.
GJK_TOLERANCE = 1e-10
GJK_MAX_ITERATIONS = 1000
CHECK_TOLERANCE_M = 1e-5  # a frame this near a checked distance gets its exact one [m]
# Bump when what ArmGeometry._build stores changes: older cache files are then ignored.
MODEL_CACHE_VERSION = 1

log = logging.getLogger(__name__)


@ranges(
    margin_m=between(0.0, 0.5, "a gap between the arms [m]"),
    max_iterations=at_least(0, "SQP iterations per window; 0 = check only"),
    ramp_s=between(0.0, 5.0, "the correction's fade [s]; 0 = per frame"),
)
@dataclass
class BilateralClearanceConfig:
    """Schema of ``clearance=bilateral``.

    Attributes:
        margin_m: smallest allowed distance between left- and right-arm geometry [m].
        max_iterations: linearised (SQP) steps per window before its remaining frames are
            called infeasible.
        ramp_s: how long a correction takes to fade into the neighbouring frames [s]; the
            smoothness weight is (ramp_s · fps)² frames². 0 repairs each frame alone.
    """

    _target_: str = "retarget_plugins.clearance.bilateral.BilateralClearance"
    margin_m: float = 0.02
    max_iterations: int = 20
    ramp_s: float = 0.15


@dataclass
class NoClearanceConfig:
    _target_: str = "retarget_plugins.clearance.bilateral.NoClearance"


def arm_collision_urdf(urdf_path: Path, links: set[str]) -> str | None:
    """The URDF's text with the collision geometry of every link but ``links`` removed, so
    only the arms' meshes are loaded (the G1's URDF holds 52 collision meshes, the arms
    10: loading them all was most of the setup time; ``benchmarks/clearance.py``,
    "Measured"). ``None`` (load the file as it is) where a kept mesh has a path relative
    to the URDF's directory, which a URDF read from text cannot resolve."""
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


def _mesh_files(
    urdf_text: str, urdf_dir: Path, links: set[str], package_dirs: list[Path]
) -> list[Path] | None:
    """The mesh files the collision geometry of ``links`` loads, resolved as Pinocchio
    resolves them (``package://<pkg>/<path>`` under a package directory, ``file://``,
    absolute, or relative to the URDF), or ``None`` when one cannot be found."""
    files = []
    for link in ET.fromstring(urdf_text).findall("link"):
        if link.get("name") not in links:
            continue
        for mesh in link.iter("mesh"):
            name = mesh.get("filename", "")
            if name.startswith("package://"):
                rest = name.removeprefix("package://")
                candidates = [d / rest for d in package_dirs]
                candidates += [d / rest.partition("/")[2] for d in package_dirs]
            elif name.startswith("file://"):
                candidates = [Path(name.removeprefix("file://"))]
            else:
                candidates = [Path(name) if Path(name).is_absolute() else urdf_dir / name]
            found = next((c for c in candidates if c.is_file()), None)
            if found is None:
                return None
            files.append(found)
    return files


def _model_cache_path(desc: Any, links: set[str], text: str) -> Path | None:
    """Where the arms' finished geometry model (hulls and pairs) is cached: a file named
    by the hash of everything it is built from -- the URDF's ``text``, the arm links, the
    mesh files (path, size, modification time), the package directories, Pinocchio's
    version. ``None`` (no cache) where a mesh cannot be located."""
    import pinocchio as pin

    urdf_path = Path(desc.urdf_path)
    package_dirs = [Path(p) for p in desc.package_dirs]
    meshes = _mesh_files(text, urdf_path.parent, links, package_dirs)
    if meshes is None:
        return None
    digest = hashlib.sha256()
    for part in (
        f"v{MODEL_CACHE_VERSION}",
        pin.__version__,
        text,
        *sorted(links),
        *map(str, package_dirs),
    ):
        digest.update(part.encode() + b"\0")
    for mesh in meshes:
        # The file's identity (path, size, modification time), as build tools key their
        # outputs: hashing the G1's meshes on every run cost a sizeable part of a cached
        # read (benchmarks/clearance.py, "Measured").
        stat = mesh.stat()
        digest.update(f"{mesh.resolve()}|{stat.st_size}|{stat.st_mtime_ns}".encode() + b"\0")
    try:
        folder = user_cache_dir("retarget-framework/collision")
    except RetargetError:
        return None
    return folder / f"{digest.hexdigest()[:32]}.bin"


def _load_cached_model(path: Path) -> Any | None:
    """The cached model, or ``None`` when absent, incomplete or damaged: its sidecar holds
    the file's SHA-256 and is written last, so a model is read only when it is whole."""
    import pinocchio as pin

    sidecar = path.with_suffix(".sha256")
    try:
        expected = sidecar.read_text().strip()
        if hashlib.sha256(path.read_bytes()).hexdigest() != expected:
            return None
        model = pin.GeometryModel()
        model.loadFromBinary(str(path))
    except (OSError, RuntimeError, ValueError):
        return None
    return model if model.collisionPairs else None


def _store_cached_model(model: Any, path: Path) -> None:
    """Write the model and then its sidecar (atomically each); a cache that cannot be
    written is skipped (it only saves the next run the mesh loading)."""
    try:
        with atomic_path(path) as tmp:
            model.saveToBinary(str(tmp))
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        with atomic_path(path.with_suffix(".sha256")) as tmp:
            tmp.write_text(digest + "\n")
    except (OSError, RuntimeError, RetargetError) as exc:
        log.debug("collision model not cached at %s: %s", path, exc)


class ArmGeometry:
    """The robot's cross-arm collision pairs in a Pinocchio geometry model."""

    def __init__(self, robot: RobotKinematics) -> None:
        import pinocchio as pin

        desc = robot.description
        arm_links = {link for arm in desc.arms for link in arm.collision_links}
        urdf_path = Path(desc.urdf_path)
        # The cache is keyed by the URDF's own text: the reduced text below is a function
        # of it and the arm links, so a run that finds the model skips that work.
        cache = _model_cache_path(desc, arm_links, urdf_path.read_text())
        self.model = _load_cached_model(cache) if cache is not None else None
        if self.model is None:
            self.model = self._build(robot, arm_links, arm_collision_urdf(urdf_path, arm_links))
            if cache is not None:
                _store_cached_model(self.model, cache)
        self.data = pin.GeometryData(self.model)
        for request in self.data.distanceRequests:
            request.gjk_tolerance = GJK_TOLERANCE
            request.gjk_max_iterations = GJK_MAX_ITERATIONS
        self.pairs = [(p.first, p.second) for p in self.model.collisionPairs]
        # The check of a frame that clears a distance: coal collision queries with it as
        # their security margin behind an AABB test per pair, in one C++ call that stops at
        # the first pair nearer (benchmarks/clearance.py: check_ms, against exact_ms for
        # every pair's distance). Its own GeometryData, so the distance queries'
        # witness points, which the gradients read, stay those of the last distance query.
        self._check_data = pin.GeometryData(self.model)
        for request in self._check_data.collisionRequests:
            request.enable_contact = False
            request.gjk_tolerance = GJK_TOLERANCE
            request.gjk_max_iterations = GJK_MAX_ITERATIONS
        self._check = pin.BroadPhaseManager_NaiveCollisionManager(
            robot.model, self.model, self._check_data
        )
        self._check_distance = np.nan
        # Broad phase: a bounding sphere per geometry (the sphere about its local AABB, in
        # its own frame), so a pair's distance has the lower bound |c1 − c2| − r1 − r2 from
        # two placements. Most frames hold the arms far apart: the bound then settles them
        # with one exact query (the nearest pair's) instead of all 25 GJK runs of the G1.
        used = sorted({g for pair in self.pairs for g in pair})
        self.objects = np.array(used, dtype=np.intp)
        centre, radius = [], []
        for g in used:
            shape = self.model.geometryObjects[g].geometry
            shape.computeLocalAABB()
            centre.append(np.asarray(shape.aabb_center, dtype=np.float64))
            radius.append(float(shape.aabb_radius))
        self.local_centre = np.array(centre)  # (G, 3) [m] in each geometry's frame
        self.radius = np.array(radius)  # (G,) [m]
        slot = {g: i for i, g in enumerate(used)}
        self.pair_slots = np.array([(slot[a], slot[b]) for a, b in self.pairs], dtype=np.intp)
        # Proxies into the model and data, fetched once: indexing one of Pinocchio's
        # vectors from Python was the largest cost of the repair's loops
        # (benchmarks/clearance.py, "Measured"). They stay valid (the vectors are never
        # resized) and see every update.
        self.results = list(self.data.distanceResults)  # (P,) per pair
        self.placements = [self.data.oMg[g] for g in used]  # (G,) per used geometry
        self.parent_joints = [int(o.parentJoint) for o in self.model.geometryObjects]
        self._local_centres = list(self.local_centre)

    @staticmethod
    def _build(robot: RobotKinematics, arm_links: set[str], reduced: str | None) -> Any:
        """The arms' geometry model from the URDF: their collision meshes loaded, the
        cross-arm pairs added, meshes replaced by their convex hulls."""
        import pinocchio as pin

        desc = robot.description
        with warnings.catch_warnings():
            # Pinocchio warns when package dirs are passed for a model without meshes.
            warnings.simplefilter("ignore", UserWarning)
            if reduced is not None:
                model = pin.buildGeomFromUrdfString(
                    robot.model,
                    reduced,
                    pin.GeometryType.COLLISION,
                    package_dirs=[str(p) for p in desc.package_dirs],
                )
            else:
                model = pin.buildGeomFromUrdf(
                    robot.model,
                    str(desc.urdf_path),
                    pin.GeometryType.COLLISION,
                    [str(p) for p in desc.package_dirs],
                )
        frame_names = [f.name for f in robot.model.frames]
        by_link: dict[str, list[int]] = {}
        for i, geom in enumerate(model.geometryObjects):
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
                model.addCollisionPair(pin.CollisionPair(a, b))
        # Meshes as their convex hulls: GJK on a hull is much faster than on the triangle
        # mesh (benchmarks/clearance.py, "Measured"), the hull contains
        # the mesh (its distance is the conservative one), and it is what MuJoCo, the
        # validator, measures a mesh by.
        for i in sorted({g for side in sides for g in side}):
            shape = model.geometryObjects[i].geometry
            if hasattr(shape, "buildConvexHull"):
                shape.buildConvexHull(True, "Qt")
                model.geometryObjects[i].geometry = shape.convex
        return model

    def clear_of(self, robot: RobotKinematics, configuration: FloatArray, distance: float) -> bool:
        """Whether every pair is at least ``distance`` [m] apart at a full configuration.
        A pair within :data:`CHECK_TOLERANCE_M` beyond it counts as nearer, so ``False``
        means "query the distances", never a missed violation."""
        import pinocchio as pin

        if distance != self._check_distance:
            for request in self._check_data.collisionRequests:
                request.security_margin = distance + CHECK_TOLERANCE_M
            self._check_distance = distance
        return not pin.computeCollisions(robot.model, robot.data, self._check, configuration, True)

    def closest(self, robot: RobotKinematics, configuration: FloatArray, distance: float) -> float:
        """The closest pair's distance [m] where it is nearer than ``distance``; elsewhere
        ``distance`` itself, a lower bound (one :meth:`clear_of` call)."""
        if self.clear_of(robot, configuration, distance):
            return distance
        return float(self.distances(robot, configuration, distance).min())

    def distances(
        self, robot: RobotKinematics, configuration: FloatArray, below: float
    ) -> FloatArray:
        """Per-pair distances (P,) [m] at a full configuration: exact for every pair that
        may be closer than ``below`` and for the nearest pair (so ``min()`` is the exact
        closest distance), a lower bound ≥ both for the others, whose GJK is skipped.

        Pairs are queried in order of their bound; once a bound reaches both ``below``
        and the nearest exact distance found, no later pair can matter.
        """
        import pinocchio as pin

        pin.updateGeometryPlacements(robot.model, robot.data, self.model, self.data, configuration)
        centre = np.array(
            [m.act(c) for m, c in zip(self.placements, self._local_centres, strict=True)]
        )
        a, b = self.pair_slots[:, 0], self.pair_slots[:, 1]
        bound = np.linalg.norm(centre[a] - centre[b], axis=1) - self.radius[a] - self.radius[b]
        out = bound.copy()
        nearest = np.inf
        for k in np.argsort(bound, kind="stable").tolist():
            if bound[k] >= below and bound[k] >= nearest:
                break
            out[k] = pin.computeDistance(self.model, self.data, k).min_distance
            nearest = min(nearest, out[k])
        return out


class BilateralClearance(ClearanceAdjuster):
    """Keeps the arms ``margin_m`` apart by minimal joint changes (module docstring)."""

    def __init__(
        self, margin_m: float = 0.02, max_iterations: int = 20, ramp_s: float = 0.15
    ) -> None:
        if not (np.isfinite(margin_m) and margin_m >= 0):
            raise ConfigError(f"clearance.margin_m must be a distance >= 0 [m], got {margin_m}")
        if int(max_iterations) != max_iterations or max_iterations < 1:
            raise ConfigError(
                f"clearance.max_iterations must be an integer >= 1, got {max_iterations}"
            )
        if not (np.isfinite(ramp_s) and ramp_s >= 0):
            raise ConfigError(f"clearance.ramp_s must be a duration >= 0 [s], got {ramp_s}")
        self.margin_m = float(margin_m)
        self.max_iterations = int(max_iterations)
        self.ramp_s = float(ramp_s)

    @staticmethod
    @functools.lru_cache(maxsize=4)
    def geometry(robot: RobotKinematics) -> ArmGeometry:
        """The arms' collision model of ``robot``, built once per robot and kept."""
        return ArmGeometry(robot)

    def pair_distances(
        self, robot: RobotKinematics, commands: FloatArray, below: float = np.inf
    ) -> FloatArray:
        """Per-pair distances (P,) [m] of one frame's commands, without gradients (the
        check every frame needs, where the gradients cost far more; see
        ``benchmarks/clearance.py``, "Measured"): exact below ``below`` and for the
        nearest pair, a lower bound elsewhere (:meth:`ArmGeometry.distances`; the default
        ``inf``: every pair exact)."""
        return self.geometry(robot).distances(robot, robot.configuration(commands), below)

    def distances(
        self, robot: RobotKinematics, commands: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Per-pair distances (P,) [m] and their gradients (P, A) w.r.t. the arm commands."""
        configuration = robot.configuration(commands)
        d = self.geometry(robot).distances(robot, configuration, np.inf)
        return d, self._gradients(robot, configuration, np.ones(d.shape, dtype=bool))

    def _gradients(
        self, robot: RobotKinematics, configuration: FloatArray, pairs: BoolArray
    ) -> FloatArray:
        """(P, A) distance gradients of the ``pairs`` (P,) (other rows zero) from the
        witness points of the last distance query, which must be of the same full
        ``configuration`` (nq,): reusing that query (not repeating it) keeps coal's warm-started GJK
        on the same sequence of queries whether or not gradients are needed."""
        import pinocchio as pin

        geo = self.geometry(robot)
        pin.computeJointJacobians(robot.model, robot.data, configuration)
        grad = np.zeros((len(geo.pairs), robot.arm_dof))
        # (6, A) arm columns of each parent joint's Jacobian and its origin [m], fetched
        # once per call: a frame's nearest pairs share links.
        jacobians: dict[int, tuple[FloatArray, FloatArray]] = {}
        for k in np.flatnonzero(pairs).tolist():
            g1, g2 = geo.pairs[k]
            res = geo.results[k]
            p1, p2 = np.asarray(res.getNearestPoint1()), np.asarray(res.getNearestPoint2())
            # coal's witness points satisfy p2 − p1 = d · normal, with the normal (o1 -> o2)
            # the direction that separates the shapes: apart (d > 0) it is p2 − p1, while
            # penetrating (d < 0) p2 − p1 points the other way, into the overlap (using it
            # there turned the gradient's sign and pushed crossed arms deeper); touching,
            # the points coincide and only the normal is defined.
            n = np.asarray(res.normal, dtype=np.float64)
            norm = np.linalg.norm(n)
            if norm > 1e-9:
                n = n / norm
            else:
                d = float(res.min_distance)
                n = (p2 - p1) / d if abs(d) > 1e-12 else n
            row = np.zeros(robot.arm_dof)
            for sign, g, p in ((-1.0, g1, p1), (1.0, g2, p2)):
                joint = geo.parent_joints[g]
                if joint not in jacobians:
                    J = pin.getJointJacobian(
                        robot.model, robot.data, joint, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
                    )
                    origin = np.asarray(robot.data.oMi[joint].translation)
                    jacobians[joint] = (np.asarray(J)[:, robot.arm_v_index], origin)
                J, origin = jacobians[joint]
                # n · v_p with v_p = v_o + ω × r (r = p − origin): n · (ω × r) = ω · (r × n).
                r = p - origin
                r_cross_n = np.array(  # np.cross's overhead dwarfs two 3-vectors
                    [
                        r[1] * n[2] - r[2] * n[1],
                        r[2] * n[0] - r[0] * n[2],
                        r[0] * n[1] - r[1] * n[0],
                    ]
                )
                row += sign * (n @ J[:3] + r_cross_n @ J[3:])
            grad[k] = row
        return grad

    def adjust(self, trajectory: RobotTrajectory, robot: RobotKinematics) -> ClearanceResult:

        T = trajectory.frames
        q = trajectory.q.copy()
        geo = self.geometry(robot)
        configurations = frame_configurations(robot, q)  # (T, nq), vectorised over frames
        closest = np.array([geo.closest(robot, c, self.margin_m) for c in configurations])
        ramp_frames = self.ramp_s * trajectory.fps
        reach = int(np.ceil(RAMP_REACH * ramp_frames))
        for a, b in _windows(closest < self.margin_m, reach):
            window = (robot, q[a:b], ramp_frames, a == 0, b == T)
            correction, closest[a:b] = self._repair_window(*window, MAX_PAIRS_PER_FRAME)
            if (closest[a:b] < self.margin_m).any():
                # Not cleared with the nearest pairs alone: once more with every pair
                # near the margin, keeping whichever leaves fewer frames too close.
                full, full_closest = self._repair_window(*window, None)
                if _score(full_closest, self.margin_m) < _score(closest[a:b], self.margin_m):
                    correction, closest[a:b] = full, full_closest
            q[a:b, : robot.arm_dof] += correction
        adjusted = np.any(q != trajectory.q, axis=1)
        infeasible = closest < self.margin_m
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

    def _repair_window(
        self,
        robot: RobotKinematics,
        commands: FloatArray,
        ramp_frames: float,
        free_start: bool,
        free_end: bool,
        max_pairs: int | None,
    ) -> tuple[FloatArray, FloatArray]:
        """The smooth correction (n, A) [rad] of one window's commands (n, C) and the
        closest distance (n,) [m] of each corrected frame (module docstring). The best
        iterate is returned (fewest frames closer than the margin, then the largest
        closest distance): where the margin cannot be reached, the window keeps the
        correction closest to clear instead of wherever the last step led."""
        n, A = commands.shape[0], robot.arm_dof
        smoothness = _smoothness_bands(n, ramp_frames**2, free_start, free_end)
        low = np.minimum(robot.arm_lower - commands[:, :A], 0.0)  # (n, A) bounds on x
        high = np.maximum(robot.arm_upper - commands[:, :A], 0.0)
        x = np.zeros((n, A))
        best_x, best_closest, best_score = x, np.full(n, -np.inf), (n + 1, np.inf)
        bound_rows: set[tuple[int, int, float]] = set()  # (frame, joint, ±1) held bounds
        identity = np.eye(A)
        # The trust region grows after a step it cut short that improved the window (the
        # linearisation held that far) and shrinks after a step that did not.
        radius, truncated = MAX_STEP_RAD, False
        for iteration in range(self.max_iterations + 1):
            frames, rows, rhs, closest = self._linearise(robot, commands, x, max_pairs)
            score = _score(closest, self.margin_m)
            if score < best_score:
                best_x, best_closest, best_score = x.copy(), closest, score
                if truncated:
                    radius = min(2.0 * radius, MAX_RADIUS_RAD)
            elif iteration > 0:
                radius = max(0.5 * radius, MIN_RADIUS_RAD)
            if score[0] == 0 or iteration == self.max_iterations or not frames:
                break
            x_new = x
            # Joint bounds join as rows while the solution leaves the joint range (each
            # pass adds at least one; A passes cover a frame's every joint).
            for _ in range(A):
                F = np.array(frames + [f for f, _, _ in bound_rows], dtype=np.intp)
                G = np.array(rows + [sign * identity[j] for _, j, sign in bound_rows]).reshape(
                    len(F), A
                )
                r = np.array(
                    rhs + [low[f, j] if sign > 0 else -high[f, j] for f, j, sign in bound_rows]
                )
                x_new = _solve_dual(smoothness, F, G, r, n)
                outside = {(int(f), int(j), 1.0) for f, j in np.argwhere(x_new < low - 1e-12)}
                outside |= {(int(f), int(j), -1.0) for f, j in np.argwhere(x_new > high + 1e-12)}
                if outside <= bound_rows:
                    break
                bound_rows |= outside
            step = np.clip(x_new, low, high) - x
            largest = float(np.abs(step).max())
            truncated = largest > radius
            x = x + step * min(1.0, radius / max(largest, 1e-12))
        return best_x, best_closest

    def _linearise(
        self, robot: RobotKinematics, commands: FloatArray, x: FloatArray, max_pairs: int | None
    ) -> tuple[list[int], list[FloatArray], list[float], FloatArray]:
        """The active constraints of the window at correction ``x``: for every pair within
        ``ACTIVE_BAND_M`` of the margin (at most the ``max_pairs`` nearest of a frame; None:
        all), its frame, gradient row (A,) and right-hand side ``margin + slack − d +
        g·x_t``; and every frame's closest distance (n,) [m], exact where it is nearer than
        margin + band (elsewhere that distance, a lower bound)."""
        A = robot.arm_dof
        geo = self.geometry(robot)
        band = self.margin_m + ACTIVE_BAND_M
        frames: list[int] = []
        rows: list[FloatArray] = []
        rhs: list[float] = []
        closest = np.empty(commands.shape[0])
        for t in range(commands.shape[0]):
            cmd = commands[t].copy()
            cmd[:A] += x[t]
            configuration = robot.configuration(cmd)
            if geo.clear_of(robot, configuration, band):
                closest[t] = band  # a lower bound: no pair is active
                continue
            d = geo.distances(robot, configuration, below=band)
            closest[t] = d.min()
            active = d < band
            if not active.any():
                continue
            if max_pairs is not None and active.sum() > max_pairs:
                active = np.zeros_like(active)
                active[np.argsort(d, kind="stable")[:max_pairs]] = True
            grad = self._gradients(robot, configuration, active)
            for k in np.flatnonzero(active).tolist():
                if np.linalg.norm(grad[k]) > GRADIENT_EPS:
                    frames.append(t)
                    rows.append(grad[k])
                    rhs.append(self.margin_m + SLACK_M - d[k] + float(grad[k] @ x[t]))
        return frames, rows, rhs, closest

    def __repr__(self) -> str:
        return (
            f"BilateralClearance(margin_m={self.margin_m}, "
            f"max_iterations={self.max_iterations}, ramp_s={self.ramp_s})"
        )


def _score(closest: FloatArray, margin_m: float) -> tuple[int, float]:
    """Order of a window's outcomes, lower is better: frames closer than the margin, then
    minus the closest distance."""
    return int((closest < margin_m).sum()), -float(closest.min())


def _windows(violating: BoolArray, reach: int) -> list[tuple[int, int]]:
    """[a, b) frame ranges: the runs of ``violating`` (T,) frames, each extended by
    ``reach`` frames on both sides (clipped to the trajectory), overlapping ones merged."""
    T = violating.shape[0]
    windows: list[tuple[int, int]] = []
    for t in np.flatnonzero(violating).tolist():
        a, b = max(t - reach, 0), min(t + reach + 1, T)
        if windows and a <= windows[-1][1]:
            windows[-1] = (windows[-1][0], b)
        else:
            windows.append((a, b))
    return windows


def _smoothness_bands(n: int, weight: float, free_start: bool, free_end: bool) -> FloatArray:
    """(2, n) upper banded form (``scipy.linalg.solveh_banded``) of M = I + weight·L, the
    Hessian of Σ|x_t|² + weight Σ|x_{t+1} − x_t|² per joint. L is the path graph's
    Laplacian with the frames beyond the window held at x = 0 (the correction fades to
    nothing at a window's edge), except at the trajectory's own ends (``free_*``)."""
    diag = np.full(n, 1.0 + 2.0 * weight)
    if free_start:
        diag[0] -= weight
    if free_end:
        diag[-1] -= weight
    bands = np.zeros((2, n))
    bands[0, 1:] = -weight
    bands[1] = diag
    return bands


def _solve_dual(
    bands: FloatArray, frames: IntArray, G: FloatArray, r: FloatArray, n: int
) -> FloatArray:
    """The minimiser x (n, A) of ½ Σ_j x[:, j]ᵀ M x[:, j] subject to G_k · x[frames_k] ≥ r_k,
    from its dual: x = M⁻¹ Σ_k λ_k e_{frames_k} G_kᵀ with λ ≥ 0 minimising
    ½ λᵀ Q λ − rᵀλ, Q_kl = (M⁻¹)_{frames_k frames_l} G_k·G_l, as the non-negative least
    squares problem min |Rλ − R⁻ᵀ r| (Q = RᵀR)."""
    from scipy.linalg import cho_factor, solve_triangular, solveh_banded
    from scipy.optimize import nnls

    used, inverse = np.unique(frames, return_inverse=True)
    unit = np.zeros((n, used.shape[0]))
    unit[used, np.arange(used.shape[0])] = 1.0
    # (n, U) the columns of M⁻¹ at the used frames (LAPACK's banded solver refuses n = 1).
    m_inv = solveh_banded(bands, unit) if n > 1 else unit / bands[1, 0]
    Q = m_inv[used][np.ix_(inverse, inverse)] * (G @ G.T)
    Q += DUAL_REGULARISATION * max(float(np.trace(Q)) / Q.shape[0], 1e-12) * np.eye(Q.shape[0])
    R, _ = cho_factor(Q, lower=False)
    R = np.triu(R)
    lam, _ = nnls(R, solve_triangular(R, r, trans="T"), maxiter=50 * Q.shape[0])
    scatter = np.zeros((used.shape[0], G.shape[1]))
    np.add.at(scatter, inverse, lam[:, None] * G)
    return m_inv @ scatter


def frame_configurations(robot: RobotKinematics, commands: FloatArray) -> FloatArray:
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
