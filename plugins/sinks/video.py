"""``side_by_side.mp4``: the source frame beside the robot rendered by MuJoCo offscreen.

Each output frame pairs one frame of the final trajectory with the source frame shown
at the same instant: the video's own frame when the observer names one
(``Observations.video_path``), otherwise a drawing of the reconstructed human projected
through the camera intrinsics (the demo input has no pixels). The reprojected 3D human
is drawn over real frames too, so a misfit is visible at a glance. The robot half is
MuJoCo's render of the robot's URDF at the frame's commands, seen from the front like
the person is; the caption gives the sequence (the sign) and each hand's state.

Rendering needs no display or GPU: MuJoCo uses software OpenGL when ``MUJOCO_GL=osmesa``
(Debian's ``libosmesa6``) or EGL. The frame helpers here are shared with the rerun sink.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from retarget_framework.errors import ConfigError, InputError, RobotDescriptionError
from retarget_framework.geometry import project
from retarget_framework.io import OutputError, atomic_path
from retarget_framework.robot import RobotKinematics
from retarget_framework.stages.sink import RunContext, SequenceResult, Sink
from retarget_framework.types import (
    HAND_INDEX,
    HAND_LITTLE,
    HAND_MIDDLE,
    HAND_RING,
    HAND_THUMB,
    HAND_WRIST,
    SIDES,
    FloatArray,
    HumanMotion,
    Observations,
)

SIDE_BY_SIDE_MP4 = "side_by_side.mp4"
UINT8 = np.uint8

# Colours are BGR (OpenCV). Left side warm, right side cool, as in the rerun recording.
SIDE_BGR: tuple[tuple[int, int, int], tuple[int, int, int]] = ((40, 110, 230), (200, 120, 30))
OBSERVED_BGR = (40, 170, 40)
CANVAS_BGR = (236, 236, 236)  # background of the drawn demo human
CAPTION_BG_BGR = (30, 30, 30)
CAPTION_FG_BGR = (255, 255, 255)
MIN_CONFIDENCE = 0.05  # 2D points below this confidence are not drawn (absent or unusable)
MIN_DEPTH_M = 1e-3  # points this close to (or behind) the camera plane are not projected [m]

# Hand skeleton: one chain per finger from the wrist, OpenPose order.
FINGER_CHAINS: tuple[tuple[int, ...], ...] = tuple(
    (HAND_WRIST, *finger)
    for finger in (HAND_THUMB, HAND_INDEX, HAND_MIDDLE, HAND_RING, HAND_LITTLE)
)

# Robot view: a free camera in front of the robot looking back at it (azimuth 180° looks
# along -x, the robot faces +x), slightly from above, like a person filmed at chest height.
CAMERA_AZIMUTH_DEG = 180.0
CAMERA_ELEVATION_DEG = -12.0
VIEW_MARGIN = 1.25  # the view's half-height is this times the arm's reach
ROBOT_ASPECT = 4.0 / 3.0  # width / height of the robot half
HEADLIGHT_AMBIENT = 0.35
HEADLIGHT_DIFFUSE = 0.5
SKY_TOP_RGB = (0.95, 0.95, 0.97)
SKY_BOTTOM_RGB = (0.70, 0.75, 0.80)
FLOOR_RGBA = (0.82, 0.82, 0.78, 1.0)
KEY_LIGHT_DIR = (-0.5, 0.0, -1.0)  # from the front (+x) and above
KEY_LIGHT_DIFFUSE = 0.5


# -- shared frame helpers ---------------------------------------------------------------------
def source_indices(n_out: int, n_source: int) -> np.ndarray:
    """(n_out,) source frame shown at each output frame.

    The output always spans the whole clip (resampling changes the rate and the playback
    speed, never the content), so output frame j shows source frame ``j · T_src / T_out``
    rounded; with equal counts it is the identity.
    """
    if n_source < 1:
        raise InputError("the sequence has no source frame to show")
    if n_out == n_source:
        return np.arange(n_out)
    return np.minimum(np.round(np.arange(n_out) * n_source / max(n_out, 1)), n_source - 1).astype(
        np.int64
    )


@dataclass(frozen=True)
class Skeleton2D:
    """Line strips of the human in pixels: arms (shoulder line, both arms) and fingers."""

    arms: list[FloatArray]  # strips of (n, 2) [px]
    hands: tuple[list[FloatArray], list[FloatArray]]  # per side, one strip per finger


def reprojected_skeleton(motion: HumanMotion, K: FloatArray, t: int) -> Skeleton2D:
    """The reconstructed human of frame t projected through the intrinsics K."""
    shoulders = project(motion.shoulders[t], K, MIN_DEPTH_M)  # (H, 2)
    elbows = project(motion.elbows[t], K, MIN_DEPTH_M)
    wrists = project(motion.wrists[t], K, MIN_DEPTH_M)
    arms = [shoulders]
    arms += [np.stack([shoulders[h], elbows[h], wrists[h]]) for h in range(len(SIDES))]
    hands_px = project(motion.hands[t], K, MIN_DEPTH_M)  # (H, 21, 2)
    hands = tuple([hands_px[h, list(chain)] for chain in FINGER_CHAINS] for h in range(len(SIDES)))
    return Skeleton2D(arms=arms, hands=(hands[0], hands[1]))


def _polyline(
    image: np.ndarray, strip: FloatArray, color: tuple[int, int, int], width: int
) -> None:
    import cv2

    if not np.all(np.isfinite(strip)):
        return
    cv2.polylines(image, [np.round(strip).astype(np.int32)], False, color, width, cv2.LINE_AA)


def draw_skeleton(image: np.ndarray, skeleton: Skeleton2D, scale: float = 1.0) -> None:
    """Draw a :class:`Skeleton2D` in place on a BGR image (pixel coordinates × scale)."""
    width = max(1, round(2 * scale))
    for strip in skeleton.arms:
        _polyline(image, strip * scale, (60, 60, 60), width + 1)
    for h in range(len(SIDES)):
        for strip in skeleton.hands[h]:
            _polyline(image, strip * scale, SIDE_BGR[h], width)


def draw_observed(image: np.ndarray, obs: Observations, t: int, scale: float = 1.0) -> None:
    """Dots at the observed 2D keypoints of frame t, sized by confidence (absent: none)."""
    import cv2

    parts = [(obs.body_2d, obs.body_2d_conf), (obs.hand_2d, obs.hand_2d_conf)]
    for points, conf in parts:
        if points is None or conf is None:
            continue
        uv, c = points[t].reshape(-1, 2) * scale, conf[t].reshape(-1)
        for (u, v), ci in zip(uv, c, strict=True):
            if ci >= MIN_CONFIDENCE and np.isfinite(u) and np.isfinite(v):
                radius = max(1, round((1.0 + 2.0 * ci) * scale))
                cv2.circle(image, (round(u), round(v)), radius, OBSERVED_BGR, -1, cv2.LINE_AA)


def render_human(obs: Observations, motion: HumanMotion, t: int, scale: float = 1.0) -> np.ndarray:
    """(h, w, 3) BGR drawing of frame t when there is no source video: the reprojected
    reconstruction over the observed keypoints, on a blank canvas of the image size."""
    w, h = obs.image_size
    image = np.empty((round(h * scale), round(w * scale), 3), dtype=UINT8)
    image[:] = CANVAS_BGR
    draw_observed(image, obs, t, scale)
    draw_skeleton(image, reprojected_skeleton(motion, obs.intrinsics, t), scale)
    return image


class SourceFrames:
    """Source frames by index, read in increasing order from the observer's video.

    Indices must not decrease (output frames go forward in time); a repeated index gives
    the cached frame, so an upsampled output reads each source frame once.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        import cv2

        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(f"source video {self.path} does not exist")
        self._capture = cv2.VideoCapture(str(self.path))
        if not self._capture.isOpened():
            raise InputError(f"OpenCV cannot open the source video {self.path}")
        self._next = 0
        self._frame: np.ndarray | None = None

    def get(self, index: int) -> np.ndarray:
        """The BGR frame at ``index`` (0-based)."""
        if index < self._next - 1:
            raise ValueError(f"frames must be read in order: {index} after {self._next - 1}")
        while self._next <= index:
            ok, frame = self._capture.read()
            if not ok:
                raise InputError(
                    f"source video {self.path} ends after {self._next} frames; frame {index} "
                    "is needed (the observations have more frames than the video)"
                )
            self._frame, self._next = frame, self._next + 1
        assert self._frame is not None
        return self._frame

    def close(self) -> None:
        self._capture.release()

    def __enter__(self) -> SourceFrames:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def source_frame_iter(
    result: SequenceResult, indices: np.ndarray, height: int | None = None
) -> Iterator[np.ndarray]:
    """BGR images of the source at the given frame indices, scaled to ``height`` rows.

    Real video frames carry the reprojected reconstruction; without a video the
    reconstruction is drawn on a blank canvas.
    """
    import cv2

    obs, motion = result.observations, result.motion
    w, h = obs.image_size
    scale = 1.0 if height is None else height / h
    if obs.video_path is None:
        for i in indices:
            yield render_human(obs, motion, int(i), scale)
        return
    with SourceFrames(obs.video_path) as frames:
        for i in indices:
            frame = frames.get(int(i))
            if obs.video_quarter_turns % 4:
                # np.rot90 turns counter-clockwise, as the observer turned the keypoints.
                frame = np.ascontiguousarray(np.rot90(frame, obs.video_quarter_turns))
            if frame.shape[1] != w or frame.shape[0] != h:
                raise InputError(
                    f"source video {obs.video_path} has {frame.shape[1]}x{frame.shape[0]} "
                    f"frames, the observations say {w}x{h}"
                )
            if scale != 1.0:
                size = (round(w * scale), round(h * scale))
                frame = cv2.resize(frame, size, interpolation=cv2.INTER_AREA)
            else:
                frame = frame.copy()
            draw_skeleton(frame, reprojected_skeleton(motion, obs.intrinsics, int(i)), scale)
            yield frame


def hand_captions(result: SequenceResult, indices: np.ndarray) -> list[str]:
    """Per output frame: ``L <state>  R <state>`` (decoded), with the raw state if it differs."""
    decoded = result.hands.states
    raw = result.hands.states_raw
    captions = []
    for i in indices:
        parts = []
        for h, letter in enumerate(("L", "R")):
            if decoded is None:
                parts.append(f"{letter} -")
                continue
            text = f"{letter} {decoded[h][int(i)]}"
            if raw is not None and raw[h][int(i)] != decoded[h][int(i)]:
                text += f" (raw {raw[h][int(i)]})"
            parts.append(text)
        captions.append("   ".join(parts))
    return captions


# -- robot rendering ---------------------------------------------------------------------------
class RobotRenderer:
    """MuJoCo offscreen renderer of a robot's URDF at command vectors.

    The URDF is loaded through MuJoCo's importer (mimic joints become equalities, which
    plain kinematics ignores, so every joint — followers included — is set from the
    Pinocchio configuration). A sky gradient, a floor and a front camera framing the
    arms' reach are added to the scene; collision geometry (group 0) is hidden so each
    part is drawn once. Close it (or use it as a context manager): an unclosed renderer
    makes the interpreter print an error at exit.
    """

    def __init__(self, robot: RobotKinematics, height: int, width: int) -> None:
        import mujoco

        self.robot = robot
        desc = robot.description
        if not desc.mujoco_compatible:
            raise RobotDescriptionError(
                f"robot {desc.name!r} is marked as not loadable by MuJoCo "
                "(mujoco_compatible=False); the video sink cannot render it"
            )
        try:
            spec = mujoco.MjSpec.from_file(str(desc.urdf_path))
            spec.add_texture(
                name="retarget_sky",
                type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                rgb1=list(SKY_TOP_RGB),
                rgb2=list(SKY_BOTTOM_RGB),
                width=64,
                height=64,
            )
            # Key light from the front and above (the headlight alone leaves the floor dark).
            spec.worldbody.add_light(
                type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                dir=list(KEY_LIGHT_DIR),
                diffuse=[KEY_LIGHT_DIFFUSE] * 3,
                castshadow=False,
            )
            floor_z = self._floor_height_m()
            spec.worldbody.add_geom(
                type=mujoco.mjtGeom.mjGEOM_PLANE,
                size=[3.0, 3.0, 0.05],
                pos=[0.0, 0.0, floor_z],
                rgba=list(FLOOR_RGBA),
                contype=0,
                conaffinity=0,
                group=2,
            )
            self.model = spec.compile()
        except (ValueError, RuntimeError) as exc:  # MuJoCo's parse/compile errors
            raise RobotDescriptionError(
                f"robot {desc.name!r}: MuJoCo cannot load {desc.urdf_path}: {exc}"
            ) from exc
        self.model.vis.headlight.ambient[:] = HEADLIGHT_AMBIENT
        self.model.vis.headlight.diffuse[:] = HEADLIGHT_DIFFUSE
        self.model.vis.global_.offwidth = max(width, int(self.model.vis.global_.offwidth))
        self.model.vis.global_.offheight = max(height, int(self.model.vis.global_.offheight))
        self.data = mujoco.MjData(self.model)
        pin_model = robot.model
        names = [pin_model.names[j] for j in range(1, pin_model.njoints) if pin_model.nqs[j] == 1]
        missing = [
            n for n in names if mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, n) < 0
        ]
        if missing:
            raise RobotDescriptionError(
                f"robot {desc.name!r}: MuJoCo's import of {desc.urdf_path} lacks joints {missing}"
            )
        self._mj_qpos = np.array([self.model.joint(n).qposadr[0] for n in names], dtype=np.int64)
        self._pin_q = np.array(
            [pin_model.idx_qs[pin_model.getJointId(n)] for n in names], dtype=np.int64
        )
        self.camera = self._front_camera()
        self.option = mujoco.MjvOption()
        self.option.geomgroup[0] = 0  # collision copies of the visual shapes
        try:
            self._renderer = mujoco.Renderer(self.model, height, width)
        except Exception as exc:  # no OpenGL context: name the setting that fixes it
            raise OutputError(
                f"MuJoCo cannot create an offscreen OpenGL context ({exc}); on a machine "
                "without a display set MUJOCO_GL=osmesa (Debian package libosmesa6) or "
                f"MUJOCO_GL=egl (current MUJOCO_GL={os.environ.get('MUJOCO_GL')!r})"
            ) from exc

    def _floor_height_m(self) -> float:
        """Floor just below the lowest point the relaxed arms reach (the base may float)."""
        feats = self.robot.reference_features
        return float(min(feats.wrist[:, 2].min(), 0.0) - 0.05)

    def _front_camera(self) -> Any:
        import mujoco

        feats = self.robot.reference_features
        reach = float(np.max(np.linalg.norm(feats.wrist - feats.shoulder, axis=1))) + 0.1
        camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        camera.lookat[:] = feats.shoulder.mean(axis=0) - np.array([0.0, 0.0, 0.1 * reach])
        half_fovy = np.deg2rad(float(self.model.vis.global_.fovy) / 2.0)
        camera.distance = VIEW_MARGIN * reach / np.tan(half_fovy)
        camera.azimuth = CAMERA_AZIMUTH_DEG
        camera.elevation = CAMERA_ELEVATION_DEG
        return camera

    def render(self, commands: FloatArray) -> np.ndarray:
        """(height, width, 3) RGB image of the robot at commands (C,) [rad]."""
        import mujoco

        q = self.robot.configuration(np.asarray(commands, dtype=np.float64))
        self.data.qpos[self._mj_qpos] = q[self._pin_q]
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        self._renderer.update_scene(self.data, camera=self.camera, scene_option=self.option)
        return np.asarray(self._renderer.render())

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> RobotRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _caption(image: np.ndarray, lines: list[str], height_px: int) -> None:
    import cv2

    band = max(14, height_px // 14)
    scale = band / 30.0
    image[:band] = CAPTION_BG_BGR
    y = round(band * 0.72)
    cv2.putText(
        image, lines[0], (6, y), cv2.FONT_HERSHEY_SIMPLEX, scale, CAPTION_FG_BGR, 1, cv2.LINE_AA
    )
    if len(lines) > 1:
        image[-band:] = CAPTION_BG_BGR
        y = image.shape[0] - round(band * 0.28)
        cv2.putText(
            image, lines[1], (6, y), cv2.FONT_HERSHEY_SIMPLEX, scale, CAPTION_FG_BGR, 1, cv2.LINE_AA
        )


def _even(n: int) -> int:
    return n + (n % 2)  # codecs want even frame sizes


class VideoSink(Sink):
    """``side_by_side.mp4``: source (or drawn demo human) | robot, captioned, one frame per
    trajectory frame at the trajectory's rate.

    Attributes:
        enabled: write the video (bound to ``output.video`` in the config).
        height: output height [px]; the source half keeps its aspect ratio, the robot half
            is 4:3.
        codec: FourCC of OpenCV's writer; ``mp4v`` (MPEG-4 Part 2) is in every OpenCV
            wheel and plays in VLC/ffmpeg-based players.
    """

    def __init__(self, enabled: bool = False, height: int = 360, codec: str = "mp4v") -> None:
        if not isinstance(height, int) or height < 64:
            raise ConfigError(
                f"sinks.video.height must be an integer of at least 64, got {height!r}"
            )
        if not isinstance(codec, str) or len(codec) != 4:
            raise ConfigError(f"sinks.video.codec must be a four-character FourCC, got {codec!r}")
        self.enabled = bool(enabled)
        self.height = _even(height)
        self.codec = codec

    def write(self, result: SequenceResult, context: RunContext) -> list[Path]:
        if not self.enabled:
            return []
        context.sequence_dir.mkdir(parents=True, exist_ok=True)
        path = context.sequence_dir / SIDE_BY_SIDE_MP4
        self.write_video(result, path)
        return [path]

    def write_video(self, result: SequenceResult, path: Path) -> Path:
        import cv2

        traj, obs = result.trajectory, result.observations
        indices = source_indices(traj.frames, obs.frames)
        w, h = obs.image_size
        left_w = _even(round(w * self.height / h))
        robot_w = _even(round(self.height * ROBOT_ASPECT))
        size = (left_w + robot_w, self.height)
        captions = hand_captions(result, indices)
        title = f"{traj.sequence}"
        with atomic_path(path) as tmp:
            # OpenCV picks the container from the file name: write a .mp4 beside the
            # temporary file, then move it onto it (same directory, atomic).
            staging = tmp.with_name(tmp.name + ".mp4")
            writer = cv2.VideoWriter(
                str(staging), cv2.VideoWriter.fourcc(*self.codec), traj.fps, size
            )
            try:
                if not writer.isOpened():
                    raise OutputError(
                        f"OpenCV cannot open a {self.codec!r} video writer for {path}; "
                        "valid on every OpenCV wheel: 'mp4v'"
                    )
                with RobotRenderer(result.robot, self.height, robot_w) as renderer:
                    frames = source_frame_iter(result, indices, self.height)
                    for j, source in enumerate(frames):
                        frame = np.empty((self.height, size[0], 3), dtype=UINT8)
                        frame[:, :left_w] = cv2.resize(source, (left_w, self.height))
                        frame[:, left_w:] = renderer.render(traj.q[j])[:, :, ::-1]
                        t_s = traj.t[j] - traj.t[0]
                        _caption(
                            frame,
                            [f"{title}   frame {j + 1}/{traj.frames}   {t_s:5.2f} s", captions[j]],
                            self.height,
                        )
                        writer.write(frame)
            finally:
                writer.release()
            try:
                if not staging.is_file() or staging.stat().st_size == 0:
                    raise OutputError(f"OpenCV wrote no video data for {path}")
                os.replace(staging, tmp)
            finally:
                staging.unlink(missing_ok=True)
        return path

    def __repr__(self) -> str:
        return f"VideoSink(enabled={self.enabled}, height={self.height}, codec={self.codec!r})"
