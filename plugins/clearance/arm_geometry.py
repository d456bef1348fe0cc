"""The two arms' collision geometry for the clearance stage: the robot's cross-arm
collision pairs in a Pinocchio geometry model (only the arms' meshes loaded, the model
cached by the URDF's text), their distances per frame with coal, and the distance
gradients of the closest pairs (``benchmarks/clearance.py`` measures each cost).
"""

from __future__ import annotations

import hashlib
import logging
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from retarget_framework.errors import RetargetError, RobotDescriptionError
from retarget_framework.io import atomic_path, user_cache_dir
from retarget_framework.robot import RobotKinematics
from retarget_framework.types import SIDES, FloatArray

# GJK stops at coal's default tolerance with witness points that are off by millimetres
# on cylinders, which makes n·(J_p2 - J_p1) disagree with the distance's true gradient
# by ~0.03 m/rad; at this tolerance they agree with finite differences to ~1e-6.
GJK_TOLERANCE = 1e-10
GJK_MAX_ITERATIONS = 1000
CHECK_TOLERANCE_M = 1e-5  # a frame this near a checked distance gets its exact one [m]
# Bump when what ArmGeometry._build stores changes: older cache files are then ignored.
MODEL_CACHE_VERSION = 1

log = logging.getLogger(__name__)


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
