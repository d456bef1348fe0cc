"""``recording.rrd``: the whole sequence in one rerun recording (``rerun recording.rrd``).

Timelines: ``frame`` (source frame index, at the source rate) and ``time`` (seconds from
the first frame). Everything measured at the source rate is on both; the final
trajectory is on both when it keeps the source's frames, and on ``time`` only after a
resampling changed its rate (its frames are then not source frames).

Entity paths (``<side>`` is ``left``/``right``, the person's anatomical sides):

- ``camera``: the pinhole (intrinsics, image size; OpenCV axes), static.
- ``camera/image``: the source frame (JPEG); without a source video, the drawing of the
  reconstructed human the video sink shows.
- ``camera/observed/<source>/body``, ``.../hand_<side>``: observed 2D keypoints, with a
  ``confidence`` value per point (points below :data:`MIN_CONFIDENCE` are absent).
  ``<source>`` names the observation sources; observers merge their sources by frame
  index, so one merged set is logged under the joined source names.
- ``camera/reprojected/body``, ``.../hand_<side>``: the 3D reconstruction projected
  through the intrinsics (line strips) — its misfit to the observations is the 2D error.
- ``world``: robot base axes (x forward, y left, z up).
- ``world/human``: the reconstructed human, placed beside the robot (a static transform
  from camera to robot axes); ``world/human/skeleton`` (shoulders, arms) and
  ``world/human/hand_<side>`` (21 landmarks as finger strips), camera coordinates [m].
- ``world/robot/<geometry>``: each visual shape of the robot's URDF (box, cylinder,
  sphere, capsule, or mesh asset), posed per frame by Pinocchio forward kinematics.
- ``world/targets/<side>/upper_arm``, ``.../forearm``: target direction arrows drawn from
  the robot's shoulder and (solved) elbow, segment-length long; ``.../palm``: the
  target palm frame (x red forward, y green lateral, z blue normal) at the robot wrist.
- ``plots/commands/<name>``, ``plots/commands_raw/<name>``: joint commands after and
  before conditioning [rad]; ``plots/errors/<term>/<side>``: per-frame errors [deg]
  (upper_arm, forearm, elbow_bend, elbow_flexion, palm; only scored frames);
  ``plots/residual``: solver residual; ``hands/<side>``: hand-state changes (text log).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from retarget_framework.errors import ConfigError
from retarget_framework.io import OutputError, atomic_path
from retarget_framework.robot import RobotKinematics
from retarget_framework.stages.sink import RunContext, SequenceResult, Sink
from retarget_framework.types import R_CAMERA_TO_ROBOT, SIDES, FloatArray
from retarget_plugins.sinks.video import (
    FINGER_CHAINS,
    MIN_CONFIDENCE,
    reprojected_skeleton,
    source_frame_iter,
)

RECORDING_RRD = "recording.rrd"
APPLICATION_ID = "retarget_framework"
FRAME_TIMELINE = "frame"
TIME_TIMELINE = "time"

# RGBA. Left side warm, right side cool (as in the side-by-side video).
SIDE_RGBA = ((230, 110, 40, 255), (30, 120, 200, 255))
OBSERVED_RGBA = (40, 170, 40, 255)
SKELETON_RGBA = (70, 70, 70, 255)
AXIS_RGBA = ((220, 40, 40, 255), (40, 180, 40, 255), (40, 80, 220, 255))
HUMAN_OFFSET_ROBOT_M = np.array([0.0, -0.9, 0.0])  # human shown to the robot's right [m]
PALM_AXIS_LENGTH_M = 0.08
ARROW_RADIUS_M = 0.008
POINT_RADIUS_PX = 2.5
# plots/errors/<term> <- the engine's per-frame series (SequenceResult.series), (T, H) [deg]
ERROR_SERIES = (
    ("upper_arm", "retarget.upper_arm_deg"),
    ("forearm", "retarget.forearm_deg"),
    ("elbow_bend", "retarget.elbow_bend_dir_deg"),
    ("elbow_flexion", "retarget.elbow_flexion_deg"),
    ("palm", "retarget.palm_deg"),
)


def _segment(name: str) -> str:
    """A rerun entity-path segment from free text (letters, digits, ``_``, ``-``, ``+``)."""
    return re.sub(r"[^A-Za-z0-9_+-]", "_", name) or "_"


def _rgba(color: Any) -> tuple[int, int, int, int]:
    c = np.clip(np.round(np.asarray(color, dtype=np.float64) * 255.0), 0, 255).astype(int)
    return (int(c[0]), int(c[1]), int(c[2]), int(c[3]) if c.size > 3 else 255)


def _robot_geometry(robot: RobotKinematics) -> tuple[Any, Any]:
    """Pinocchio visual geometry model and data of the robot's URDF."""
    import pinocchio as pin

    desc = robot.description
    dirs = [str(p) for p in desc.package_dirs]
    try:
        model = pin.buildGeomFromUrdf(
            robot.model, str(desc.urdf_path), pin.GeometryType.VISUAL, package_dirs=dirs
        )
    except (RuntimeError, ValueError) as exc:
        raise OutputError(
            f"robot {desc.name!r}: cannot read the visual geometry of {desc.urdf_path}: {exc}"
        ) from exc
    return model, pin.GeometryData(model)


def _shape(geometry: Any) -> tuple[Any | None, str]:
    """The rerun archetype of one Pinocchio geometry object, or None and why not."""
    import rerun as rr

    shape = geometry.geometry
    kind = type(shape).__name__
    color = _rgba(geometry.meshColor)
    scale = np.asarray(geometry.meshScale, dtype=np.float64)
    if kind == "Box":
        return rr.Boxes3D(half_sizes=[np.asarray(shape.halfSide)], colors=[color]), ""
    if kind == "Cylinder":  # along z, centred, like URDF and rerun
        return rr.Cylinders3D(
            lengths=[2.0 * shape.halfLength], radii=[shape.radius], colors=[color]
        ), ""
    if kind == "Capsule":
        return rr.Capsules3D(
            lengths=[2.0 * shape.halfLength],
            radii=[shape.radius],
            translations=[[0.0, 0.0, -shape.halfLength]],
            colors=[color],
        ), ""
    if kind == "Sphere":
        return rr.Ellipsoids3D(half_sizes=[[shape.radius] * 3], colors=[color]), ""
    path = Path(str(geometry.meshPath))
    if path.suffix.lower() in (".stl", ".obj", ".glb", ".gltf") and path.is_file():
        if not np.allclose(scale, 1.0):
            return None, f"mesh {path.name} has a non-unit scale {scale.tolist()}"
        return rr.Asset3D(path=path, albedo_factor=color), ""
    return None, f"{kind} geometry ({path.name or 'no mesh file'}) has no rerun equivalent"


class RerunSink(Sink):
    """``recording.rrd``: video frames, 2D observations and reprojections, the 3D human,
    the posed robot, the geometric targets and the time series (module docstring).

    Attributes:
        enabled: write the recording (bound to ``output.rerun`` in the config).
        images: log the source frames (JPEG); off saves most of the file size.
        jpeg_quality: JPEG quality of the logged frames, 1-100.
    """

    def __init__(self, enabled: bool = False, images: bool = True, jpeg_quality: int = 80) -> None:
        if not isinstance(jpeg_quality, int) or not 1 <= jpeg_quality <= 100:
            raise ConfigError(
                f"sinks.rerun.jpeg_quality must be an integer in [1, 100], got {jpeg_quality!r}"
            )
        self.enabled = bool(enabled)
        self.images = bool(images)
        self.jpeg_quality = jpeg_quality

    def write(self, result: SequenceResult, context: RunContext) -> list[Path]:
        if not self.enabled:
            return []
        context.sequence_dir.mkdir(parents=True, exist_ok=True)
        path = context.sequence_dir / RECORDING_RRD
        self.write_recording(result, path)
        return [path]

    def write_recording(self, result: SequenceResult, path: Path) -> Path:
        import rerun as rr

        with atomic_path(path) as tmp:
            rec = rr.RecordingStream(APPLICATION_ID, send_properties=False)
            try:
                rec.save(tmp, default_blueprint=self._blueprint())
                rec.send_recording_name(result.trajectory.sequence)
                self._log_static(rec, result)
                self._log_camera(rec, result)
                self._log_human(rec, result)
                self._log_robot(rec, result)
                self._log_targets(rec, result)
                self._log_series(rec, result)
                rec.flush()
            finally:
                rec.disconnect()
        return path

    # -- layout -------------------------------------------------------------------------------
    @staticmethod
    def _blueprint() -> Any:
        import rerun.blueprint as rrb

        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial2DView(origin="camera", name="source"),
                rrb.Spatial3DView(origin="world", name="human and robot"),
                rrb.Vertical(
                    rrb.TimeSeriesView(origin="plots/errors", name="errors [deg]"),
                    rrb.TimeSeriesView(origin="plots/commands", name="commands [rad]"),
                ),
                column_shares=[2, 3, 2],
            ),
            collapse_panels=False,
        )

    @staticmethod
    def _set_source_time(rec: Any, frame: int, fps: float) -> None:
        rec.set_time(FRAME_TIMELINE, sequence=frame)
        rec.set_time(TIME_TIMELINE, duration=frame / fps)

    @staticmethod
    def _source_indexes(result: SequenceResult, frames: np.ndarray) -> list[Any]:
        import rerun as rr

        fps = result.observations.fps
        return [
            rr.TimeColumn(FRAME_TIMELINE, sequence=frames),
            rr.TimeColumn(TIME_TIMELINE, duration=frames / fps),
        ]

    @staticmethod
    def _trajectory_indexes(result: SequenceResult) -> list[Any]:
        import rerun as rr

        traj = result.trajectory
        indexes = [rr.TimeColumn(TIME_TIMELINE, duration=traj.t - traj.t[0])]
        if traj.frames == result.observations.frames:
            indexes.insert(0, rr.TimeColumn(FRAME_TIMELINE, sequence=np.arange(traj.frames)))
        return indexes

    def _log_static(self, rec: Any, result: SequenceResult) -> None:
        import rerun as rr

        obs = result.observations
        rec.log(
            "camera",
            rr.Pinhole(
                image_from_camera=obs.intrinsics,
                resolution=list(obs.image_size),
                camera_xyz=rr.ViewCoordinates.RDF,
            ),
            static=True,
        )
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        robot = result.robot
        human_mid = np.median(result.motion.shoulders[result.motion.valid].mean(axis=1), axis=0)
        if not np.all(np.isfinite(human_mid)):
            human_mid = result.motion.shoulders.mean(axis=(0, 1))
        robot_mid = robot.reference_features.shoulder.mean(axis=0)
        rec.log(
            "world/human",
            rr.Transform3D(
                mat3x3=R_CAMERA_TO_ROBOT,
                translation=robot_mid + HUMAN_OFFSET_ROBOT_M - R_CAMERA_TO_ROBOT @ human_mid,
            ),
            static=True,
        )

    # -- 2D -----------------------------------------------------------------------------------
    def _log_camera(self, rec: Any, result: SequenceResult) -> None:
        import cv2
        import rerun as rr

        obs, motion = result.observations, result.motion
        source = _segment("+".join(obs.sources) if obs.sources else "observations")
        frames = np.arange(obs.frames)
        images = source_frame_iter(result, frames) if self.images else None
        params = [int(cv2.IMWRITE_JPEG_QUALITY), self.jpeg_quality]
        for t in frames:
            self._set_source_time(rec, int(t), obs.fps)
            if images is not None:
                ok, jpeg = cv2.imencode(".jpg", next(images), params)
                if not ok:
                    raise OutputError(f"cannot JPEG-encode frame {t} of {obs.sequence!r}")
                rec.log(
                    "camera/image",
                    rr.EncodedImage(contents=jpeg.tobytes(), media_type="image/jpeg"),
                )
            parts = [("body", obs.body_2d, obs.body_2d_conf)]
            if obs.hand_2d is not None and obs.hand_2d_conf is not None:
                parts += [
                    (f"hand_{side}", obs.hand_2d[:, h], obs.hand_2d_conf[:, h])
                    for h, side in enumerate(SIDES)
                ]
            for name, points, conf in parts:
                if points is None or conf is None:
                    continue
                keep = conf[t] >= MIN_CONFIDENCE
                rec.log(
                    f"camera/observed/{source}/{name}",
                    rr.Points2D(points[t][keep], radii=POINT_RADIUS_PX, colors=OBSERVED_RGBA),
                    rr.AnyValues(confidence=conf[t][keep]),
                )
            skeleton = reprojected_skeleton(motion, obs.intrinsics, int(t))
            rec.log(
                "camera/reprojected/body",
                rr.LineStrips2D(_finite(skeleton.arms), colors=SKELETON_RGBA, radii=1.5),
            )
            for h, side in enumerate(SIDES):
                rec.log(
                    f"camera/reprojected/hand_{side}",
                    rr.LineStrips2D(_finite(skeleton.hands[h]), colors=SIDE_RGBA[h], radii=1.0),
                )

    # -- 3D -----------------------------------------------------------------------------------
    def _log_human(self, rec: Any, result: SequenceResult) -> None:
        import rerun as rr

        motion = result.motion
        for t in range(motion.frames):
            self._set_source_time(rec, t, result.observations.fps)
            s, e, w = motion.shoulders[t], motion.elbows[t], motion.wrists[t]
            strips = [s] + [np.stack([s[h], e[h], w[h]]) for h in range(len(SIDES))]
            rec.log(
                "world/human/skeleton", rr.LineStrips3D(strips, colors=SKELETON_RGBA, radii=0.01)
            )
            for h, side in enumerate(SIDES):
                fingers = [motion.hands[t, h, list(chain)] for chain in FINGER_CHAINS]
                rec.log(
                    f"world/human/hand_{side}",
                    rr.LineStrips3D(fingers, colors=SIDE_RGBA[h], radii=0.004),
                )

    def _log_robot(self, rec: Any, result: SequenceResult) -> None:
        import pinocchio as pin
        import rerun as rr

        robot, traj = result.robot, result.trajectory
        geom_model, geom_data = _robot_geometry(robot)
        logged: list[tuple[int, str]] = []
        skipped = []
        for g, obj in enumerate(geom_model.geometryObjects):
            archetype, why = _shape(obj)
            if archetype is None:
                skipped.append(f"{obj.name}: {why}")
                continue
            entity = f"world/robot/{_segment(obj.name)}"
            rec.log(entity, archetype, static=True)
            logged.append((g, entity))
        if skipped:
            rec.log("world/robot/skipped", rr.TextDocument("\n".join(skipped)), static=True)
        T = traj.frames
        rotations = np.empty((len(logged), T, 3, 3))
        translations = np.empty((len(logged), T, 3))
        for j in range(T):
            q = robot.configuration(traj.q[j])
            pin.forwardKinematics(robot.model, robot.data, q)
            pin.updateGeometryPlacements(robot.model, robot.data, geom_model, geom_data)
            for k, (g, _) in enumerate(logged):
                placement = geom_data.oMg[g]
                rotations[k, j] = placement.rotation
                translations[k, j] = placement.translation
        indexes = self._trajectory_indexes(result)
        for k, (_, entity) in enumerate(logged):
            rec.send_columns(
                entity,
                indexes=indexes,
                columns=rr.Transform3D.columns(translation=translations[k], mat3x3=rotations[k]),
            )

    def _log_targets(self, rec: Any, result: SequenceResult) -> None:
        import rerun as rr

        targets, robot = result.targets, result.robot
        feats = robot.features_batch(result.ik.q_arms)  # the solved pose at source frames
        ref = robot.reference_features
        upper_len = np.linalg.norm(ref.elbow - ref.shoulder, axis=1)  # (H,) [m]
        fore_len = np.linalg.norm(ref.wrist - ref.elbow, axis=1)
        for t in range(targets.frames):
            self._set_source_time(rec, t, result.observations.fps)
            for h, side in enumerate(SIDES):
                base = f"world/targets/{side}"
                if not targets.active[t, h]:
                    rec.log(base, rr.Clear(recursive=True))
                    continue
                if targets.upper_arm_dir_robot is not None:
                    rec.log(
                        f"{base}/upper_arm",
                        rr.Arrows3D(
                            origins=[feats.shoulder[t, h]],
                            vectors=[targets.upper_arm_dir_robot[t, h] * upper_len[h]],
                            colors=SIDE_RGBA[h],
                            radii=ARROW_RADIUS_M,
                        ),
                    )
                if targets.forearm_dir_robot is not None:
                    rec.log(
                        f"{base}/forearm",
                        rr.Arrows3D(
                            origins=[feats.elbow[t, h]],
                            vectors=[targets.forearm_dir_robot[t, h] * fore_len[h]],
                            colors=SIDE_RGBA[h],
                            radii=ARROW_RADIUS_M,
                        ),
                    )
                axes = targets.palm_rotation_robot[t, h].T * PALM_AXIS_LENGTH_M  # rows = axes
                rec.log(
                    f"{base}/palm",
                    rr.Arrows3D(
                        origins=np.repeat(feats.wrist[t, h][None], 3, axis=0),
                        vectors=axes,
                        colors=AXIS_RGBA,
                        radii=ARROW_RADIUS_M / 2,
                    ),
                )

    # -- time series --------------------------------------------------------------------------
    def _log_series(self, rec: Any, result: SequenceResult) -> None:
        import rerun as rr

        traj, raw = result.trajectory, result.trajectory_before_filter
        final_indexes = self._trajectory_indexes(result)
        raw_frames = np.arange(raw.frames)
        raw_indexes = self._source_indexes(result, raw_frames)
        for c, name in enumerate(traj.names):
            segment = _segment(name)
            rec.send_columns(
                f"plots/commands/{segment}",
                indexes=final_indexes,
                columns=rr.Scalars.columns(scalars=traj.q[:, c]),
            )
            rec.send_columns(
                f"plots/commands_raw/{segment}",
                indexes=raw_indexes,
                columns=rr.Scalars.columns(scalars=raw.q[:, c]),
            )
        rec.send_columns(
            "plots/residual", indexes=raw_indexes, columns=rr.Scalars.columns(scalars=raw.residual)
        )
        for term, key in ERROR_SERIES:
            if key not in result.series:
                continue
            values: FloatArray = np.asarray(result.series[key], dtype=np.float64)
            for h, side in enumerate(SIDES):
                scored = np.flatnonzero(np.isfinite(values[:, h]))
                if scored.size == 0:
                    continue
                rec.send_columns(
                    f"plots/errors/{term}/{side}",
                    indexes=self._source_indexes(result, scored),
                    columns=rr.Scalars.columns(scalars=values[scored, h]),
                )
        states = result.hands.states
        if states is not None:
            for h, side in enumerate(SIDES):
                previous = None
                for t, state in enumerate(states[h]):
                    if state != previous:
                        self._set_source_time(rec, t, result.observations.fps)
                        rec.log(f"hands/{side}", rr.TextLog(f"{side} hand: {state}"))
                        previous = state

    def __repr__(self) -> str:
        return (
            f"RerunSink(enabled={self.enabled}, images={self.images}, "
            f"jpeg_quality={self.jpeg_quality})"
        )


def _finite(strips: list[FloatArray]) -> list[FloatArray]:
    """Strips with every point finite (points behind the camera have no projection)."""
    return [s for s in strips if np.all(np.isfinite(s))]
