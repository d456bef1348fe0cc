"""The video observer: input validation, the perception cache, and the real MediaPipe on
short clips of the shared videos (the full videos and command-line runs are ``slow``)."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.geometry import project
from retarget_framework.types import BODY_KEYPOINTS, LEFT, RIGHT
from retarget_plugins.observers.video.geometry import default_intrinsics, palm_size
from retarget_plugins.observers.video.observations import (
    observations_from_perception,
    turned_perception,
    upright_turns,
)
from retarget_plugins.observers.video.observer import VideoObserver

DATA = Path(__file__).resolve().parents[3] / ".." / "shared" / "data"
VIDEOS = DATA / "videos"
HAND3D = DATA / "hand3d" / "hand_open_close_right_joints.npz"
SHORT_CLIP_FRAMES = 30
HAND3D_RESIDUAL_MAX = 0.05  # palm-scale units, the acceptance bound
RIGHT_HAND_FRACTION_MIN = 0.9  # of hand_open_close's frames


def _kabsch_residual(ours: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Per-landmark residual (N, 21) of wrist-centred hands after palm-scale normalisation
    and the per-frame best rotation about the wrist (Kabsch, reflections excluded)."""
    a = ours / palm_size(ours)[:, None, None]
    b = ref / palm_size(ref)[:, None, None]
    U, _, Vt = np.linalg.svd(np.einsum("npi,npj->nij", b, a))
    D = np.tile(np.eye(3), (len(a), 1, 1))
    D[:, 2, 2] = np.sign(np.linalg.det(U @ Vt))
    R = U @ D @ Vt
    return np.linalg.norm(np.einsum("nij,npj->npi", R, a) - b, axis=-1)


# ------------------------------------------------------------------------- input errors


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b"this is not a video\n", "cannot open this file as a video"),
        (b"", r"the file is empty \(0 bytes\), not a video"),
    ],
)
def test_non_videos_fail_clearly(tmp_path: Path, content: bytes, match: str) -> None:
    bad = tmp_path / "clip.mp4"
    bad.write_bytes(content)
    with pytest.raises(InputError, match=match) as info:
        VideoObserver(path=str(bad), cache_dir=str(tmp_path / "cache"))
    assert str(bad) in str(info.value)


@pytest.mark.parametrize("keep", ["head", "tail"])
def test_truncated_videos_fail_clearly(tmp_path: Path, keep: str) -> None:
    data = (VIDEOS / "asl_house.mp4").read_bytes()
    half = len(data) // 2
    bad = tmp_path / "cut.mp4"
    bad.write_bytes(data[:half] if keep == "head" else data[half:])
    with pytest.raises(InputError, match=r"cut\.mp4"):
        VideoObserver(path=str(bad), cache_dir=str(tmp_path / "cache"))


def test_missing_file_and_bad_options(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such file"):
        VideoObserver(path=str(tmp_path / "nope.mp4"))
    with pytest.raises(ConfigError, match=r"observer\.path"):
        VideoObserver(path="???")
    with pytest.raises(ConfigError, match="focal_px"):
        VideoObserver(path=str(VIDEOS / "asl_house.mp4"), focal_px=-1.0)
    with pytest.raises(ConfigError, match="hand_model_complexity"):
        VideoObserver(path=str(VIDEOS / "asl_house.mp4"), hand_model_complexity=3)


# ------------------------------------------------------------------ real MediaPipe, short


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("perception_cache")


def test_short_signing_clip(cache_dir: Path) -> None:
    """asl_house's first 30 frames: the signer's body, both hands once they rise."""
    obs = VideoObserver(
        path=str(VIDEOS / "asl_house.mp4"), max_frames=SHORT_CLIP_FRAMES, cache_dir=str(cache_dir)
    ).observe("asl_house")
    k = {name: i for i, name in enumerate(BODY_KEYPOINTS)}
    assert obs.frames == SHORT_CLIP_FRAMES and obs.fps == pytest.approx(25.0)
    assert obs.image_size == (320, 240) and obs.valid.all()
    body = obs.init_body_3d
    assert body is not None and np.isfinite(body).all()
    shoulder_m = np.linalg.norm(body[:, k["left_shoulder"]] - body[:, k["right_shoulder"]], axis=-1)
    assert np.all((shoulder_m > 0.25) & (shoulder_m < 0.45))  # an adult's shoulders
    assert np.all((body[..., 2] > 0.5) & (body[..., 2] < 5.0))  # in front of the camera
    # The person's left shoulder appears on the image right (facing the camera).
    assert np.all(obs.body_2d[:, k["left_shoulder"], 0] > obs.body_2d[:, k["right_shoulder"], 0])
    # The 3D initialisation reprojects near the 2D keypoints it was placed on.
    reproj = np.linalg.norm(project(body, obs.intrinsics) - obs.body_2d, axis=-1)
    upper = [k[n] for n in ("left_shoulder", "right_shoulder", "nose")]
    assert np.median(reproj[:, upper]) < 15.0  # [px] in a 320x240 image
    seen = obs.hand_local_conf > 0
    assert seen[:, LEFT].sum() >= 5 and seen[:, RIGHT].sum() >= 5
    # Hands sit at the body's wrists and their wrist-local 3D starts at the wrist.
    d = np.linalg.norm(
        obs.hand_2d[:, :, 0] - obs.body_2d[:, [k["left_wrist"], k["right_wrist"]]], axis=-1
    )
    assert np.nanmedian(d) < 20.0
    np.testing.assert_allclose(obs.hand_local_3d[seen][:, 0], 0.0, atol=1e-12)
    palm = palm_size(obs.hand_local_3d[seen])
    assert np.all((palm > 0.05) & (palm < 0.14))  # [m]
    np.testing.assert_allclose(
        obs.init_hand_3d[seen][:, 0, 2], body[:, [k["left_wrist"], k["right_wrist"]]][seen][:, 2]
    )
    assert np.all(np.isnan(obs.hand_2d[~seen])) and np.all(obs.hand_2d_conf[~seen] == 0)


def test_a_rotated_recording_is_turned_upright(cache_dir: Path, tmp_path: Path) -> None:
    """asl_house's first 30 frames as a camera held sideways records them (turned 90°
    clockwise): the observer finds the turn and sees an upright person; turning the
    upright clip's perception and back is exact."""
    import cv2

    observer = VideoObserver(
        path=str(VIDEOS / "asl_house.mp4"), max_frames=SHORT_CLIP_FRAMES, cache_dir=str(cache_dir)
    )
    perception = observer.perceive()
    assert upright_turns(perception) == 0
    clockwise = turned_perception(perception, 3)
    assert (clockwise.width, clockwise.height) == (perception.height, perception.width)
    assert upright_turns(clockwise) == 1
    back = turned_perception(clockwise, 1)
    for name, value in perception.arrays().items():
        np.testing.assert_allclose(back.arrays()[name], value, atol=1e-9, err_msg=name)
    K = default_intrinsics(perception.width, perception.height, None)
    a = observations_from_perception(perception, K, sequence="a", mirrored=False, source="a")
    b = observations_from_perception(back, K, sequence="a", mirrored=False, source="a")
    np.testing.assert_allclose(b.body_2d, a.body_2d, atol=1e-6)

    capture = cv2.VideoCapture(str(VIDEOS / "asl_house.mp4"))
    path = tmp_path / "sideways.mp4"
    writer = None
    for _ in range(SHORT_CLIP_FRAMES):
        ok, frame = capture.read()
        assert ok
        frame = cv2.rotate(frame, cv2.ROTATE_90_CLOCKWISE)
        if writer is None:
            size = (frame.shape[1], frame.shape[0])
            writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, size)
        writer.write(frame)
    assert writer is not None
    writer.release()
    obs = VideoObserver(path=str(path), cache_dir=str(cache_dir)).observe("sideways")
    kept = VideoObserver(path=str(path), cache_dir=str(cache_dir), upright=False)
    assert obs.video_quarter_turns == 1 and obs.image_size == (320, 240)
    assert any("a rotated recording" in note for note in obs.notes)
    assert kept.observe("sideways").video_quarter_turns == 0
    k = {name: i for i, name in enumerate(BODY_KEYPOINTS)}
    body = obs.body_2d
    seen = np.isfinite(body[:, [k["nose"], k["left_shoulder"], k["right_shoulder"]]]).all(
        axis=(1, 2)
    )
    assert seen.sum() >= SHORT_CLIP_FRAMES // 2
    # Upright and facing the camera: the nose above the shoulders, the left on the right.
    shoulders_y = 0.5 * (body[:, k["left_shoulder"], 1] + body[:, k["right_shoulder"], 1])
    assert np.all(body[seen, k["nose"], 1] < shoulders_y[seen])
    assert np.all(body[seen, k["left_shoulder"], 0] > body[seen, k["right_shoulder"], 0])


def test_perception_is_cached_by_content_and_settings(cache_dir: Path, tmp_path: Path) -> None:
    clip = tmp_path / "renamed.mp4"
    clip.write_bytes((VIDEOS / "sign_one_hand.mp4").read_bytes())
    first = VideoObserver(path=str(clip), max_frames=10, cache_dir=str(cache_dir))
    assert not first.cache_file.exists()
    a = first.observe("renamed")
    assert first.cache_file.exists()
    with np.load(first.cache_file, allow_pickle=False) as data:
        assert all(data[name].dtype != object for name in data.files)
    start = time.perf_counter()
    again = VideoObserver(path=str(clip), max_frames=10, cache_dir=str(cache_dir))
    b = again.observe("renamed")
    assert time.perf_counter() - start < 1.0  # no MediaPipe
    np.testing.assert_array_equal(a.hand_2d, b.hand_2d)
    np.testing.assert_array_equal(a.init_body_3d, b.init_body_3d)
    # The report quotes a cached perception's time as cached, never as this run's.
    timing_a = [n for n in a.notes if "MediaPipe perception" in n]
    timing_b = [n for n in b.notes if "MediaPipe perception" in n]
    assert len(timing_a) == 1 and "cache" not in timing_a[0]
    assert len(timing_b) == 1 and "read from the cache" in timing_b[0]
    assert "cached timing" in timing_b[0] and str(first.cache_file) in timing_b[0]
    # Another focal length reuses the perception; another perception setting does not.
    c = VideoObserver(path=str(clip), max_frames=10, cache_dir=str(cache_dir), focal_px=500.0)
    assert c.cache_file == first.cache_file
    assert not np.allclose(c.observe("renamed").init_body_3d, a.init_body_3d)
    other = VideoObserver(
        path=str(clip), max_frames=10, cache_dir=str(cache_dir), hand_model_complexity=0
    )
    assert other.cache_file != first.cache_file


def test_hand_close_up_has_the_right_hand_and_no_body(cache_dir: Path) -> None:
    kwargs = {
        "path": str(VIDEOS / "hand_open_close.mp4"),
        "max_frames": SHORT_CLIP_FRAMES,
        "cache_dir": str(cache_dir),
    }
    with pytest.raises(InputError, match="no body") as info:
        VideoObserver(**kwargs).observe("hand_open_close")
    assert "require_body=false" in str(info.value)
    obs = VideoObserver(**kwargs, require_body=False).observe("hand_open_close")
    assert not np.isfinite(obs.init_body_3d).any()
    seen = obs.hand_local_conf > 0
    assert seen[:, RIGHT].sum() >= RIGHT_HAND_FRACTION_MIN * SHORT_CLIP_FRAMES
    assert not seen[:, LEFT].any()
    ref = np.load(HAND3D)["joints"][:SHORT_CLIP_FRAMES].astype(np.float64)
    ok = seen[:, RIGHT]
    residual = _kabsch_residual(obs.hand_local_3d[ok, RIGHT], ref[ok])
    assert residual.mean() <= HAND3D_RESIDUAL_MAX
    # Without a body the hand is placed at its own depth, in front of the camera.
    assert np.all(
        (obs.init_hand_3d[ok, RIGHT, 0, 2] > 0.2) & (obs.init_hand_3d[ok, RIGHT, 0, 2] < 3)
    )


# ------------------------------------------------------------------------- full videos


@pytest.mark.slow
def test_full_hand_open_close_acceptance(tmp_path: Path) -> None:
    obs = VideoObserver(
        path=str(VIDEOS / "hand_open_close.mp4"), require_body=False, cache_dir=str(tmp_path)
    ).observe("hand_open_close")
    assert obs.frames == 621
    seen = obs.hand_local_conf[:, RIGHT] > 0
    assert seen.mean() >= RIGHT_HAND_FRACTION_MIN
    ref = np.load(HAND3D)["joints"].astype(np.float64)
    residual = _kabsch_residual(obs.hand_local_3d[seen, RIGHT], ref[seen])
    assert residual.mean() <= HAND3D_RESIDUAL_MAX


def _retarget(video: str, out: Path, *overrides: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [
            "retarget",
            "+robot=haier_s01",
            "+solver=placo",
            "observer=video",
            f"observer.path={VIDEOS / video}",
            f"output.dir={out}",
            "progress=false",
            *overrides,
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )


@pytest.mark.slow
@pytest.mark.parametrize(("video", "min_both"), [("asl_house", 20), ("sign_one_hand", 0)])
def test_retarget_signing_videos(video: str, min_both: int, tmp_path: Path) -> None:
    proc = _retarget(f"{video}.mp4", tmp_path / "out")
    assert proc.returncode == 0, proc.stderr[-2000:]
    metrics = json.loads((tmp_path / "out" / video / "metrics.json").read_text())
    assert metrics["validation.finite"] == 1.0
    assert metrics["validation.joint_limit_violations"] == 0
    obs = VideoObserver(path=str(VIDEOS / f"{video}.mp4")).observe(video)
    seen = obs.hand_local_conf > 0
    assert seen.all(axis=1).sum() >= min_both
    assert seen.any(axis=1).sum() >= 20


@pytest.mark.slow
def test_retarget_hand_close_up_with_the_default_reconstruction(tmp_path: Path) -> None:
    """``observer.require_body=false`` on the hand close-up, default settings
    (``reconstruction=unified``): the hand-only initialisation of the rig
    (:func:`~retarget_plugins.human.rig.hand_only.hand_only_landmarks`). The decoded right hand
    closes twice, around frames 255-280 and 605-620 (as ``reconstruction=framewise``
    decodes it: fist 259-280, 606-620), and is open over the long open stretches; both
    arms stay at the robot's reference (no body is observed in any frame)."""
    out = tmp_path / "out"
    proc = _retarget("hand_open_close.mp4", out, "observer.require_body=false")
    assert proc.returncode == 0, proc.stderr[-2000:]
    metrics = json.loads((out / "hand_open_close" / "metrics.json").read_text())
    assert metrics["validation.finite"] == 1.0
    assert metrics["validation.joint_limit_violations"] == 0
    with np.load(out / "hand_open_close" / "trajectory.npz", allow_pickle=False) as f:
        right = np.asarray(f["hand_states"][RIGHT])
        names = [str(n) for n in f["names"]]
        q = f["q"]
    fist = np.flatnonzero(right == "fist")
    first, second = fist[fist < 450], fist[fist >= 450]
    assert 250 <= first.min() <= 260 and 276 <= first.max() <= 285
    assert first.size == first.max() - first.min() + 1  # one closing, no fist elsewhere
    assert 600 <= second.min() <= 610 and second.max() >= 618
    assert second.size == second.max() - second.min() + 1
    assert set(right[32:254]) == {"open"} and set(right[285:451]) == {"open"}
    arm_joints = ("shoulder", "elbow", "wrist")
    arms = [i for i, n in enumerate(names) if any(j in n for j in arm_joints)]
    assert len(arms) == 14 and np.ptp(q[:, arms], axis=0).max() == 0.0


@pytest.mark.slow
def test_retarget_hand_close_up_fails_clearly(tmp_path: Path) -> None:
    proc = _retarget("hand_open_close.mp4", tmp_path / "out")
    assert proc.returncode != 0
    assert "no body" in proc.stderr and "Traceback" not in proc.stderr
    assert not list((tmp_path / "out").glob("*/trajectory.npz"))
