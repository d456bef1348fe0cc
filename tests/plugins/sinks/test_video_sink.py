"""The video sink: one captioned frame per trajectory frame, a robot half that moves."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from visual_cases import FPS, context, demo_result

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.geometry import project
from retarget_framework.plugins import options
from retarget_plugins.filters.smoothing import ResampleFilter
from retarget_plugins.sinks.video import (
    ROBOT_ASPECT,
    SIDE_BY_SIDE_MP4,
    VideoSink,
    source_indices,
)

HEIGHT_PX = 120  # small frames keep the software renderer fast
# The robot half changes across frames: at least MIN_MOVING_FRACTION of its pixels have a
# temporal std above MOVING_PIXEL_STD [grey levels of 255]. Measured at 120 px: the
# fixture's arm swing moves 3.5 % of the pixels; a static robot 0 % (codec noise < 4).
MOVING_PIXEL_STD = 15.0
MIN_MOVING_FRACTION = 0.01
SOURCE_LEVEL_TOL = 12.0  # grey levels: mp4v on flat frames errs by up to ~6
MIN_SPATIAL_STD = 5.0  # a frame of the robot half is not one flat colour [grey levels]
SHARED_DATA = Path(__file__).resolve().parents[4] / "shared" / "data"


def _read_video(path: Path) -> tuple[np.ndarray, float]:
    """(N, h, w, 3) BGR frames and the stored frame rate."""
    import cv2

    capture = cv2.VideoCapture(str(path))
    assert capture.isOpened()
    fps = float(capture.get(cv2.CAP_PROP_FPS))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(frame)
    capture.release()
    return np.stack(frames), fps


def _robot_half(frames: np.ndarray) -> np.ndarray:
    """The robot render without the caption bands (which change with the frame counter)."""
    height = frames.shape[1]
    band = max(14, height // 14)
    return frames[:, band:-band, -round(height * ROBOT_ASPECT) :].astype(np.float64)


def _moving_fraction(frames: np.ndarray) -> float:
    robot = _robot_half(frames)
    return float(np.mean(robot.std(axis=0).max(axis=-1) > MOVING_PIXEL_STD))


def _assert_robot_moves(frames: np.ndarray) -> None:
    assert _moving_fraction(frames) >= MIN_MOVING_FRACTION
    assert min(f.std() for f in _robot_half(frames)) > MIN_SPATIAL_STD


def test_source_indices_cover_the_clip() -> None:
    np.testing.assert_array_equal(source_indices(5, 5), np.arange(5))
    np.testing.assert_array_equal(source_indices(6, 3), [0, 0, 1, 2, 2, 2])  # j·3/6 rounded
    np.testing.assert_array_equal(source_indices(3, 6), [0, 2, 4])
    with pytest.raises(InputError):
        source_indices(3, 0)


def test_project_pinhole_and_behind_camera() -> None:
    K = np.array([[500.0, 0.0, 320.0], [0.0, 400.0, 240.0], [0.0, 0.0, 1.0]])
    uv = project(np.array([[0.2, -0.1, 2.0], [0.0, 0.0, -1.0]]), K)
    np.testing.assert_allclose(uv[0], [320 + 500 * 0.1, 240 - 400 * 0.05])
    assert np.all(np.isnan(uv[1]))


def test_video_has_one_frame_per_trajectory_frame_and_the_robot_moves(haier, tmp_path) -> None:
    result = demo_result(haier)
    ctx = context(tmp_path)
    written = VideoSink(enabled=True, height=HEIGHT_PX).write(result, ctx)
    assert written == [ctx.sequence_dir / SIDE_BY_SIDE_MP4]
    assert not list(ctx.sequence_dir.glob(".*"))  # no temporary file left behind
    frames, fps = _read_video(written[0])
    assert frames.shape[0] == result.trajectory.frames
    assert fps == pytest.approx(FPS)
    w, h = result.observations.image_size
    assert frames.shape[1:] == (HEIGHT_PX, round(w * HEIGHT_PX / h) + round(HEIGHT_PX * 4 / 3), 3)
    _assert_robot_moves(frames)


def test_static_robot_fails_the_motion_check(haier, tmp_path) -> None:
    """The pixel check is not vacuous: a robot holding one pose does not pass it."""
    result = demo_result(haier)
    still = np.tile(result.trajectory.q[:1], (result.trajectory.frames, 1))
    result = dataclasses.replace(result, trajectory=dataclasses.replace(result.trajectory, q=still))
    (path,) = VideoSink(enabled=True, height=HEIGHT_PX).write(result, context(tmp_path))
    frames, _ = _read_video(path)
    assert _moving_fraction(frames) < MIN_MOVING_FRACTION / 10


def test_resampled_trajectory_gives_the_requested_frame_count(haier, tmp_path) -> None:
    result = demo_result(haier)
    resampled = ResampleFilter(fps=2 * FPS).apply(result.trajectory, haier)
    result = dataclasses.replace(result, trajectory=resampled)
    (path,) = VideoSink(enabled=True, height=HEIGHT_PX).write(result, context(tmp_path))
    frames, fps = _read_video(path)
    assert frames.shape[0] == resampled.frames == 2 * result.observations.frames
    assert fps == pytest.approx(2 * FPS)


def test_source_video_frames_are_shown_at_their_instant(haier, tmp_path) -> None:
    """A synthetic source whose frame i has grey level 40·(i mod 6): the left half follows
    it frame by frame (the 40-level steps are far above mp4v's error on flat frames)."""
    import cv2

    result = demo_result(haier)
    obs = result.observations
    w, h = obs.image_size
    source = tmp_path / "source.mp4"
    writer = cv2.VideoWriter(str(source), cv2.VideoWriter.fourcc(*"mp4v"), FPS, (w, h))
    levels = 40.0 * (np.arange(obs.frames) % 6)
    for level in levels:
        writer.write(np.full((h, w, 3), level, dtype=np.uint8))
    writer.release()
    result = dataclasses.replace(
        result, observations=dataclasses.replace(obs, video_path=str(source))
    )
    (path,) = VideoSink(enabled=True, height=HEIGHT_PX).write(result, context(tmp_path))
    frames, _ = _read_video(path)
    band = max(14, HEIGHT_PX // 14)
    left = frames[:, band:-band, : round(w * HEIGHT_PX / h)].astype(np.float64)
    # the median ignores the reprojected skeleton drawn over the frame
    shown = np.median(left.reshape(left.shape[0], -1), axis=1)
    np.testing.assert_allclose(shown, levels, atol=SOURCE_LEVEL_TOL)


def test_missing_source_video_is_an_input_error(haier, tmp_path) -> None:
    result = demo_result(haier)
    missing = tmp_path / "nope.mp4"
    result = dataclasses.replace(
        result, observations=dataclasses.replace(result.observations, video_path=str(missing))
    )
    with pytest.raises(InputError, match=r"nope\.mp4"):
        VideoSink(enabled=True, height=HEIGHT_PX).write(result, context(tmp_path))
    assert not (tmp_path / "person" / SIDE_BY_SIDE_MP4).exists()


def test_disabled_and_bad_options(haier, tmp_path) -> None:
    assert VideoSink(enabled=False).write(demo_result(haier), context(tmp_path)) == []
    with pytest.raises(ConfigError, match=r"sinks\.video\.height"):
        VideoSink(height=10)
    with pytest.raises(ConfigError, match=r"sinks\.video\.codec"):
        VideoSink(codec="mpeg4")


def test_switches_bind_the_sinks() -> None:
    from hydra import compose, initialize_config_module

    from retarget_framework.plugins import register_configs

    register_configs()
    with initialize_config_module(config_module="retarget_conf", version_base="1.3"):
        base = ["+robot=haier_s01", "+solver=pinocchio"]
        default = compose("config", overrides=base)
        on = compose("config", overrides=[*base, "output.video=true", "output.rerun=true"])
    assert default.sinks.video.enabled is default.output.video
    assert default.sinks.rerun.enabled is default.output.rerun
    assert on.sinks.video.enabled is True and on.sinks.rerun.enabled is True
    order = list(on.sinks)
    assert order.index("plots") < order.index("report")
    assert order.index("video") < order.index("report")


@pytest.mark.slow
@pytest.mark.skipif(
    "video" not in options("observer"),
    reason="the `video` observer (MediaPipe on a video file) is not registered yet",
)
def test_asl_house_writes_recording_and_video(tmp_path: Path) -> None:
    """Acceptance: the real clip gives a recording and a video with every source frame."""
    from hydra import compose, initialize_config_module

    from retarget_framework.cli import run_config
    from retarget_framework.plugins import register_configs

    clip = SHARED_DATA / "videos" / "asl_house.mp4"
    register_configs()
    with initialize_config_module(config_module="retarget_conf", version_base="1.3"):
        cfg = compose(
            "config",
            overrides=[
                "+robot=haier_s01",
                "+solver=pinocchio",
                "observer=video",
                f"observer.path={clip}",
                "progress=false",
                f"output.dir={tmp_path / 'run'}",
                "output.video=true",
                "output.rerun=true",
            ],
        )
    summary = run_config(cfg)
    seq_dir = Path(summary["output_dir"]) / "asl_house"
    frames, _ = _read_video(seq_dir / SIDE_BY_SIDE_MP4)
    assert frames.shape[0] == 73  # the clip's frame count (data/README.md)
    _assert_robot_moves(frames)
    from rerun.chunk import RrdReader

    seen: dict[str, set[int]] = {}
    for chunk in RrdReader(seq_dir / "recording.rrd").stream():
        if "frame" in chunk.timeline_names:
            values = chunk.to_record_batch().column("frame").to_pylist()
            seen.setdefault(chunk.entity_path, set()).update(values)
    for entity in ("/camera/image", "/camera/reprojected/body", "/world/human/skeleton"):
        assert seen[entity] == set(range(73)), entity
    report = (seq_dir / "report.md").read_text()
    assert "side_by_side.mp4" in report and "recording.rrd" in report
