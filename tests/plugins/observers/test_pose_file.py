"""The pose_file observer on the real .pose files (two Holistic recordings, the 2D-only
COCO-WholeBody and OpenPose files and the football clip through Holistic) and on layouts
written here (reduced Holistic, OpenPose, COCO-WholeBody and Holistic files of the demo's
true motion, broken files)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pose_format import Pose
from pose_format.utils.generic import reduce_holistic
from synthetic_pose import IMAGE_SIZE, demo_truth, write_holistic, write_wholebody

from retarget_framework.errors import InputError
from retarget_framework.geometry import project
from retarget_framework.types import BODY_KEYPOINTS, LEFT, RIGHT
from retarget_plugins.observers.pose_file.observations import perspective_hands, turned_upright
from retarget_plugins.observers.pose_file.observer import PoseFileObserver
from retarget_plugins.observers.pose_file.reader import read_pose_file

DATA = Path(__file__).resolve().parents[3] / ".." / "shared" / "data"
POSES = DATA / "pose"
FILE_A = POSES / "sign_hand_estimation_a.pose"
FILE_B = POSES / "sign_hand_estimation_b.pose"
POSE2D = DATA / "pose2d"
WHOLEBODY = POSE2D / "football_wholebody2d.pose"
OPENPOSE = POSE2D / "openpose137_sample.pose"
FOOTBALL_HOLISTIC = POSE2D / "football_holistic.pose"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"{DATA} (the shared data) is missing")
K = {name: i for i, name in enumerate(BODY_KEYPOINTS)}
# Hand slice of the 576-point Holistic layout: POSE 33 + FACE 468, then left 21, right 21.
HANDS = slice(501, 543)
LEFT_HAND = slice(501, 522)


def _load(path: Path) -> Pose:
    return Pose.read(path.read_bytes())


def _write(pose: Pose, path: Path) -> Path:
    with path.open("wb") as f:
        pose.write(f)
    return path


@needs_data
def test_real_files_read_with_the_world_quirk_undone() -> None:
    a, b = read_pose_file(FILE_A), read_pose_file(FILE_B)
    assert a.layout == b.layout == "holistic"
    assert a.world_rescaled and b.world_rescaled
    # Undone, the world landmarks are metric: shoulders ~0.3 m apart, hips ~0.2 m.
    for pf in (a, b):
        width = np.linalg.norm(pf.world_m[:, 11] - pf.world_m[:, 12], axis=-1)
        assert 0.25 < np.nanmedian(width) < 0.45
    # The files' hands: a has only its left component, b only its right.
    assert a.hands_present[:, 0].sum() == 90 and not a.hands_present[:, 1].any()
    assert b.hands_present[:, 1].sum() == 103 and not b.hands_present[:, 0].any()
    assert a.fps == pytest.approx(30.007, abs=1e-3) and (a.width, a.height) == (2688, 1512)


@needs_data
def test_directory_gives_one_sequence_per_file() -> None:
    observer = PoseFileObserver(str(POSES))
    assert observer.sequences() == ["sign_hand_estimation_a", "sign_hand_estimation_b"]
    obs = observer.observe("sign_hand_estimation_b")
    assert obs.frames == 121 and obs.valid.all()
    body = obs.init_body_3d
    assert body is not None and np.isfinite(body).all()
    assert np.all(body[..., 2] > 0)  # in front of the camera
    seen = obs.hand_local_conf > 0
    assert seen.any(axis=1).sum() >= 100
    np.testing.assert_allclose(obs.hand_local_3d[seen][:, 0], 0.0, atol=1e-12)
    palm = np.linalg.norm(obs.hand_local_3d[seen][:, 9], axis=-1)  # wrist -> middle MCP
    assert 0.06 < np.median(palm) < 0.14  # [m]
    # Hands start where the body's wrist is (same depth, own 2D ray).
    sides = np.nonzero(seen)
    wrist_kp = np.array([K["left_wrist"], K["right_wrist"]])[sides[1]]
    np.testing.assert_allclose(obs.init_hand_3d[seen][:, 0, 2], body[sides[0], wrist_kp, 2])


@needs_data
def test_hands_swapped_in_the_file_are_put_back_by_geometry(tmp_path: Path) -> None:
    pose = _load(FILE_B)
    reference = PoseFileObserver(str(FILE_B)).observe("sign_hand_estimation_b")
    data = pose.body.data
    swapped = np.ma.concatenate(
        [data[:, :, :501], data[:, :, 522:543], data[:, :, 501:522], data[:, :, 543:]], axis=2
    )
    conf = pose.body.confidence
    pose.body.data = swapped
    pose.body.confidence = np.concatenate(
        [conf[:, :, :501], conf[:, :, 522:543], conf[:, :, 501:522], conf[:, :, 543:]], axis=2
    )
    path = _write(pose, tmp_path / "swapped.pose")
    obs = PoseFileObserver(str(path)).observe("swapped")
    np.testing.assert_array_equal(obs.hand_2d_conf, reference.hand_2d_conf)
    np.testing.assert_allclose(obs.hand_2d, reference.hand_2d)


@needs_data
def test_reduced_layout_is_lifted_from_2d(tmp_path: Path) -> None:
    path = _write(reduce_holistic(_load(FILE_A)), tmp_path / "reduced.pose")
    pf = read_pose_file(path)
    assert pf.layout == "holistic (reduced)" and pf.world_m is None
    obs = PoseFileObserver(str(path)).observe("reduced")
    assert np.all(obs.body_2d_conf[:, K["nose"]] == 0)  # the reduced layout drops the face
    assert np.isfinite(obs.body_2d[:, K["neck"]]).all()  # the shoulder midpoint
    assert any("lifted from 2D" in note for note in obs.notes)
    body = obs.init_body_3d
    assert body is not None
    arms = [K[f"{s}_{j}"] for s in ("left", "right") for j in ("shoulder", "elbow", "wrist")]
    shoulders = (obs.body_2d_conf[:, [K["left_shoulder"], K["right_shoulder"]]] > 0).all(axis=1)
    lifted = body[shoulders][:, arms]
    assert np.isfinite(lifted).all() and np.all(lifted[..., 2] > 0)
    # The lifted shoulders reproject onto their keypoints smoothed over 2 frames (this
    # messy recording's keypoints jump by tens of pixels; its wrists by hundreds).
    sh = [K["left_shoulder"], K["right_shoulder"]]
    err = np.linalg.norm(project(body[:, sh], obs.intrinsics) - obs.body_2d[:, sh], axis=-1)
    assert np.median(err) < 15.0  # [px] of a 2688 x 1512 image
    # MediaPipe's relative depth is kept: hands back-projected at the lifted wrist.
    seen = obs.hand_local_conf > 0
    assert seen.any() and obs.hand_local_3d is not None
    np.testing.assert_allclose(obs.hand_local_3d[seen][:, 0], 0.0, atol=1e-12)
    palm = np.linalg.norm(obs.hand_local_3d[seen][:, 9], axis=-1)  # wrist -> middle MCP
    assert 0.05 < np.median(palm) < 0.14  # [m]


def test_openpose_layout_maps_by_name(tmp_path: Path) -> None:
    from pose_format.numpy import NumPyPoseBody
    from pose_format.pose_header import PoseHeader, PoseHeaderComponent, PoseHeaderDimensions
    from pose_format.utils.openpose import BODY_POINTS, HAND_POINTS

    T = 3
    comps = [
        PoseHeaderComponent("pose_keypoints_2d", BODY_POINTS, [], [(255, 0, 0)], "XYC"),
        PoseHeaderComponent("hand_left_keypoints_2d", HAND_POINTS, [], [(0, 255, 0)], "XYC"),
        PoseHeaderComponent("hand_right_keypoints_2d", HAND_POINTS, [], [(0, 0, 255)], "XYC"),
    ]
    n = len(BODY_POINTS) + 2 * len(HAND_POINTS)
    data = np.zeros((T, 1, n, 2), dtype=np.float32)
    conf = np.zeros((T, 1, n), dtype=np.float32)
    where = {name: i for i, name in enumerate(BODY_POINTS)}
    layout = {"RShoulder": (200, 200), "LShoulder": (400, 200), "RElbow": (180, 300)}
    layout |= {"LElbow": (420, 300), "RWrist": (190, 400), "LWrist": (410, 400)}
    for name, xy in layout.items():
        data[:, 0, where[name]] = xy
        conf[:, 0, where[name]] = 0.9
    left0 = len(BODY_POINTS)
    # The file's "left" hand lies at the person's right wrist: geometry must move it.
    data[:, 0, left0 : left0 + 21] = (190, 410) + np.arange(21)[:, None]
    conf[:, 0, left0 : left0 + 21] = 0.8
    header = PoseHeader(0.1, PoseHeaderDimensions(640, 480, 1), comps)
    pose = Pose(header, NumPyPoseBody(25.0, data, conf))
    obs = PoseFileObserver(str(_write(pose, tmp_path / "op.pose"))).observe("op")
    np.testing.assert_allclose(obs.body_2d[:, K["left_wrist"]], [[410, 400]] * T)
    assert np.all(obs.body_2d_conf[:, K["neck"]] == 0)  # BODY_25's neck was not set
    # The file's confidences, on the side geometry chose.
    assert np.all(obs.hand_2d_conf[:, RIGHT] == pytest.approx(0.8))
    assert np.all(obs.hand_2d_conf[:, LEFT] == 0)
    # Lifted from 2D: every arm keypoint on its ray, the hips unseen.
    assert obs.init_body_3d is not None
    arms = [K[f"{s}_{j}"] for s in ("left", "right") for j in ("shoulder", "elbow", "wrist")]
    lifted = obs.init_body_3d[:, arms]
    np.testing.assert_allclose(project(lifted, obs.intrinsics), obs.body_2d[:, arms], atol=1e-6)
    assert np.isnan(obs.init_body_3d[:, [K["left_hip"], K["right_hip"]]]).all()


@needs_data
def test_a_file_without_hands_fails_clearly(tmp_path: Path) -> None:
    pose = _load(FILE_A)
    mask = np.ma.getmaskarray(pose.body.data).copy()
    mask[:, :, HANDS] = True
    pose.body.data = np.ma.masked_array(np.ma.getdata(pose.body.data), mask=mask)
    pose.body.confidence[:, :, HANDS] = 0
    path = _write(pose, tmp_path / "nohands.pose")
    with pytest.raises(InputError, match="no hand in any of its 91 frames") as info:
        PoseFileObserver(str(path))
    assert str(path) in str(info.value)


@needs_data
def test_nan_in_an_unmasked_point_fails_clearly(tmp_path: Path) -> None:
    pose = _load(FILE_A)
    values = np.ma.getdata(pose.body.data).copy()
    values[7, 0, LEFT_HAND.start + 3, 0] = np.nan
    pose.body.data = np.ma.masked_array(values, mask=np.ma.getmaskarray(pose.body.data))
    path = _write(pose, tmp_path / "nan.pose")
    with pytest.raises(InputError, match="LEFT_HAND_LANDMARKS at frame 7"):
        PoseFileObserver(str(path))


@pytest.mark.parametrize(
    ("content", "match"),
    [(b"", "empty"), (b"hello, not a pose file\n", "not a readable pose-format")],
)
def test_non_pose_files_fail_clearly(tmp_path: Path, content: bytes, match: str) -> None:
    path = tmp_path / "bad.pose"
    path.write_bytes(content)
    with pytest.raises(InputError, match=match):
        PoseFileObserver(str(path))


def test_missing_paths_fail_clearly(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such file"):
        PoseFileObserver(str(tmp_path / "absent.pose"))
    with pytest.raises(InputError, match="holds no"):
        PoseFileObserver(str(tmp_path))


@needs_data
@pytest.mark.slow
def test_retarget_runs_on_the_shared_pose_files(tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = subprocess.run(
        [
            "retarget",
            "+robot=haier_s01",
            "+solver=placo",
            "observer=pose_file",
            f"observer.path={POSES}",
            f"output.dir={out}",
            "progress=false",
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["sequences"]) == {"sign_hand_estimation_a", "sign_hand_estimation_b"}
    for metrics in summary["sequences"].values():
        assert metrics["validation.finite"] == 1.0
        assert metrics["validation.joint_limit_violations"] == 0


@pytest.mark.slow
def test_sequences_whose_names_sanitise_alike_keep_their_own_folders(tmp_path: Path) -> None:
    """``日本.pose`` and ``中国.pose`` both sanitise to ``_``: before, summary.json listed
    both while ``_/`` held only the last trajectory (exit 0). Each now has its folder
    (the sanitised name and a hash of the original), recorded in summary.json, and the
    original name is kept in both JSON files."""
    clips = tmp_path / "clips"
    clips.mkdir()
    frames = {}
    for name, demo in (("日本", "person"), ("中国", "work")):
        truth = demo_truth(demo)
        write_holistic(clips / f"{name}.pose", truth)
        frames[name] = truth.body_3d.shape[0]
    out = tmp_path / "out"
    proc = subprocess.run(
        [
            *(sys.executable, "-c", "from retarget_framework.cli import main; main()"),
            *("+robot=haier_s01", "+solver=batched", "solver.library_size=256"),
            *("solver.workers=1", "reconstruction=framewise", "repair=none"),
            *("~sinks.plots", "~sinks.rerun", "~sinks.video", "progress=false"),
            "observer=pose_file",
            f"observer.path={clips}",
            f"output.dir={out}",
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["sequences"]) == set(summary["directories"]) == set(frames)
    folders = summary["directories"]
    assert folders["日本"] != folders["中国"] and all(f.startswith("_-") for f in folders.values())
    assert sorted(p.name for p in out.iterdir() if p.is_dir() and p.name != ".hydra") == sorted(
        folders.values()
    )
    for name, folder in folders.items():
        metrics = json.loads((out / folder / "metrics.json").read_text())
        assert metrics["sequence"] == summary["sequences"][name]["sequence"] == name
        assert metrics["frames"] == frames[name]
        with np.load(out / folder / "trajectory.npz", allow_pickle=False) as npz:
            assert npz["q"].shape == (frames[name], 26)
        assert (out / folder / "frame_errors.npz").is_file()
    # retarget-report finds each sequence's per-frame errors in its own folder.
    from retarget_framework.report import load_sweep

    (variant,) = load_sweep(out)
    assert {n: d.name for n, d in variant.sequence_dirs.items()} == folders


# ------------------------------------------------- synthetic files of the demo's truth


def _palm_rotation_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    def frames(h: np.ndarray) -> np.ndarray:
        x = h[..., 9, :] - h[..., 0, :]
        x /= np.linalg.norm(x, axis=-1, keepdims=True)
        y = h[..., 5, :] - h[..., 17, :]
        y -= np.sum(y * x, axis=-1, keepdims=True) * x
        y /= np.linalg.norm(y, axis=-1, keepdims=True)
        return np.stack([x, y, np.cross(x, y)], axis=-1)

    Ra, Rb = frames(a), frames(b)
    cos = (np.trace(np.einsum("...ji,...jk->...ik", Ra, Rb), axis1=-2, axis2=-1) - 1) / 2
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


# Exact input: the reader's hands are the true hands up to the file's float32 storage
# (measured 6e-5 mm, 5e-5°); the weak-perspective reading they replace was 6.7 mm and
# 4.7° (mean over the 16 sequences; 10.0 mm and 6.6° on the worst).
EXACT_HAND_MM = 1e-2
EXACT_PALM_DEG = 1e-2


@pytest.mark.parametrize("sequence", ["person", "grasp_right_high", "thank_you"])
def test_holistic_hands_are_back_projected_exactly(sequence: str, tmp_path: Path) -> None:
    truth = demo_truth(sequence)
    path = write_holistic(tmp_path / f"{sequence}.pose", truth)
    obs = PoseFileObserver(str(path), focal_px=float(truth.K[0, 0])).observe(sequence)
    seen = obs.hand_local_conf > 0
    assert seen.all() and obs.hand_local_3d is not None and obs.init_hand_3d is not None
    true_local = truth.motion.hands - truth.motion.hands[:, :, :1]
    err_mm = 1000 * np.linalg.norm(obs.hand_local_3d - true_local, axis=-1)
    assert err_mm.max() < EXACT_HAND_MM
    assert _palm_rotation_deg(obs.hand_local_3d, true_local).max() < EXACT_PALM_DEG
    np.testing.assert_allclose(obs.init_hand_3d, truth.motion.hands, atol=1e-5)


def test_perspective_hands_lie_on_their_rays_at_the_relative_depth() -> None:
    K = np.array([[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 1.0]])
    points = np.array([[[0.1, 0.2, 2.0], [0.15, 0.1, 1.9], [-0.05, 0.3, 2.2]]])
    pixels = project(points, K)
    W = 640
    rel = (points[..., 2] - points[:, :1, 2]) * K[0, 0] / (points[:, :1, 2] * W)
    np.testing.assert_allclose(perspective_hands(pixels, rel, points[:, 0, 2], K, W), points)


def test_coco_wholebody_of_the_truth_is_lifted_close_to_it(tmp_path: Path) -> None:
    """The 2D-only path end to end in the observer: COCO-WholeBody pixels of the demo's
    true motion (confidence 0.9) lifted to 3D; bounds as the lift's own tests (upper arm
    2.6°, forearm 5.3° mean over the 16 sequences), per sequence 3.5° / 7.5°."""
    for sequence in ("person", "work", "grasp_left_mid"):
        truth = demo_truth(sequence)
        path = write_wholebody(tmp_path / f"{sequence}.pose", truth)
        obs = PoseFileObserver(str(path), focal_px=float(truth.K[0, 0])).observe(sequence)
        assert read_pose_file(path).layout == "coco-wholebody"
        body = obs.init_body_3d
        assert body is not None and obs.hand_local_3d is not None
        m = truth.motion
        pairs = {"upper": ("shoulder", "elbow", m.shoulders, m.elbows)}
        pairs["forearm"] = ("elbow", "wrist", m.elbows, m.wrists)
        for name, (a, b, ta, tb) in pairs.items():
            lifted = (
                body[:, [K[f"left_{b}"], K[f"right_{b}"]]]
                - body[:, [K[f"left_{a}"], K[f"right_{a}"]]]
            )
            true = tb - ta
            cos = (
                np.sum(lifted * true, -1)
                / np.linalg.norm(lifted, axis=-1)
                / np.linalg.norm(true, axis=-1)
            )
            error = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))).mean()
            assert error < (3.5 if name == "upper" else 7.5), (sequence, name, error)
        # Hands: lifted wherever seen, trusted as much as their keypoints.
        assert np.all(obs.hand_local_conf == pytest.approx(0.9))
        true_local = m.hands - m.hands[:, :, :1]
        assert _palm_rotation_deg(obs.hand_local_3d, true_local).mean() < 1.0


def test_waist_crop_is_not_a_rotated_recording(tmp_path: Path) -> None:
    truth = demo_truth("person")
    cropped = write_holistic(tmp_path / "cropped.pose", truth, image_size=(640, 300))
    notes = " | ".join(PoseFileObserver(str(cropped)).observe("cropped").notes)
    assert "rotated" not in notes
    assert "outside the header's 640x300 image (below it) (the person is cropped" in notes
    rotated = write_holistic(tmp_path / "rotated.pose", truth, rotate=True)
    notes = " | ".join(PoseFileObserver(str(rotated), upright=False).observe("rotated").notes)
    assert "the body's vertical lies along the image's x axis" in notes and "rotated" in notes


def test_rotated_recording_is_turned_upright(tmp_path: Path) -> None:
    """A recording turned by 90° (pixels and MediaPipe's image-aligned world landmarks)
    gives the observations of the upright recording, and says so."""
    truth = demo_truth("person")
    upright_file = write_holistic(tmp_path / "upright.pose", truth)
    rotated_file = write_holistic(tmp_path / "rotated.pose", truth, rotate=True)
    pf = turned_upright(read_pose_file(rotated_file))
    assert pf.quarter_turns == 1
    assert (pf.width, pf.height) == IMAGE_SIZE
    expected = read_pose_file(upright_file)
    np.testing.assert_allclose(pf.body_px, expected.body_px, atol=1e-3)
    assert pf.world_m is not None and expected.world_m is not None
    np.testing.assert_allclose(pf.world_m, expected.world_m, atol=1e-5)
    a = PoseFileObserver(str(rotated_file)).observe("rotated")
    b = PoseFileObserver(str(upright_file)).observe("upright")
    assert any("turned upright before reconstruction" in n for n in a.notes)
    assert not any("x axis" in n for n in a.notes)
    np.testing.assert_allclose(a.init_body_3d, b.init_body_3d, atol=1e-4, equal_nan=True)
    np.testing.assert_allclose(a.hand_local_3d, b.hand_local_3d, atol=1e-4, equal_nan=True)
    np.testing.assert_allclose(a.body_2d, b.body_2d, atol=1e-3, equal_nan=True)
    # An upright recording is left as it is.
    assert turned_upright(expected) is expected


@needs_data
@pytest.mark.parametrize("path", [FILE_A, FILE_B])
def test_real_rotated_recordings_are_noted(path: Path) -> None:
    obs = PoseFileObserver(str(path), upright=False).observe(path.stem)
    assert any("the body's vertical lies along the image's x axis" in n for n in obs.notes)
    obs = PoseFileObserver(str(path)).observe(path.stem)
    assert any("turned upright before reconstruction" in n for n in obs.notes)


def test_unmasked_low_confidence_hands_are_absent(tmp_path: Path) -> None:
    """MMPose never masks a point: a hand it does not see comes with confidences ~0.01."""
    truth = demo_truth("work")
    path = write_wholebody(tmp_path / "work.pose", truth)
    pose = _load(path)
    conf = pose.body.confidence
    conf[10:20, :, 23 + 68 : 23 + 68 + 21] = 0.01  # the left hand, frames 10-19
    pose.body.confidence = conf
    path = _write(pose, tmp_path / "unseen.pose")
    pf = read_pose_file(path)
    assert not pf.hands_present[10:20, LEFT].any() and pf.hands_present[:10, LEFT].all()
    obs = PoseFileObserver(str(path), focal_px=float(truth.K[0, 0])).observe("unseen")
    assert np.all(obs.hand_2d_conf[10:20, LEFT] == 0)


# ------------------------------------------------------------- real 2D-only files


@needs_data
def test_real_coco_wholebody_file_is_lifted() -> None:
    """Regression values of football_wholebody2d.pose (MMPose), checked against the same
    clip's MediaPipe world landmarks (football_holistic.pose): the shoulders' depth within
    0.1 m of MediaPipe's (1.90 vs 1.92 m measured), the wrists' within 0.1 m (0.02 m)."""
    obs = PoseFileObserver(str(WHOLEBODY)).observe(WHOLEBODY.stem)
    holistic = PoseFileObserver(str(FOOTBALL_HOLISTIC)).observe(FOOTBALL_HOLISTIC.stem)
    assert read_pose_file(WHOLEBODY).layout == "coco-wholebody" and obs.frames == 62
    body, reference = obs.init_body_3d, holistic.init_body_3d
    assert body is not None and reference is not None
    assert np.isfinite(body[:, 2:]).all()  # shoulders, elbows, wrists, hips in every frame
    shoulders = [K["left_shoulder"], K["right_shoulder"]]
    wrists = [K["left_wrist"], K["right_wrist"]]
    assert abs(np.median(body[:, shoulders, 2]) - np.median(reference[:, shoulders, 2])) < 0.1
    assert np.median(np.abs(body[:, wrists, 2] - reference[:, wrists, 2])) < 0.1
    assert (obs.hand_local_conf > 0).all()  # both hands lifted in every frame
    palm = np.linalg.norm(obs.hand_local_3d[..., 9, :], axis=-1)  # wrist -> middle MCP
    assert 0.07 < np.median(palm) < 0.12
    assert any("lift2d: body lifted from 2D in 62 frames" in n for n in obs.notes)
    # The lift is a start, not 3D evidence; MediaPipe's world landmarks are, as far as
    # their 2D keypoints are confident.
    assert obs.init_body_3d_conf is not None and not obs.init_body_3d_conf.any()
    np.testing.assert_array_equal(holistic.init_body_3d_conf, holistic.body_2d_conf)


@needs_data
def test_real_openpose_file_is_lifted_and_its_header_doubted() -> None:
    obs = PoseFileObserver(str(OPENPOSE)).observe(OPENPOSE.stem)
    assert read_pose_file(OPENPOSE).layout == "openpose" and obs.frames == 93
    body = obs.init_body_3d
    assert body is not None
    arms = [K[f"{s}_{j}"] for s in ("left", "right") for j in ("shoulder", "elbow", "wrist")]
    assert np.isfinite(body[:, arms]).all()  # the missing left wrist (44 frames) bridged
    assert np.isnan(body[:, [K["left_hip"], K["right_hip"]]]).all()
    seen = obs.hand_2d_conf[..., 0] > 0
    assert seen.sum(axis=0).tolist() == [41, 52]
    assert any("the header's size (and the default camera" in n for n in obs.notes)


# The acceptance bound on the football pair; measured 6.4° (upper arm) and 2.9°
# (forearm) when this test was written.
PAIR_MAX_DEG = 8.0


@needs_data
@pytest.mark.slow
def test_retarget_runs_on_the_2d_only_files_and_agrees_with_holistic(tmp_path: Path) -> None:
    """The three pose2d files end to end with default settings; the 2D-only football
    clip's robot against the same clip's Holistic run: the mean angle between the two
    trajectories' upper-arm and forearm directions (robot forward kinematics)."""
    from retarget_framework.robot_yaml import UrdfRobot
    from retarget_plugins.robots.haier_s01 import ROBOT_FILE

    out = tmp_path / "out"
    proc = subprocess.run(
        [
            "retarget",
            "+robot=haier_s01",
            "+solver=placo",
            "observer=pose_file",
            f"observer.path={POSE2D}",
            f"output.dir={out}",
            "progress=false",
        ],
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["sequences"]) == {WHOLEBODY.stem, OPENPOSE.stem, FOOTBALL_HOLISTIC.stem}
    for metrics in summary["sequences"].values():
        assert metrics["validation.finite"] == 1.0
        assert metrics["validation.joint_limit_violations"] == 0
    kin = UrdfRobot(str(ROBOT_FILE)).kinematics

    def features(name: str):  # type: ignore[no-untyped-def]
        with np.load(out / name / "trajectory.npz", allow_pickle=False) as f:
            return kin.features_batch(f["q"][:, : kin.arm_dof])

    a, b = features(WHOLEBODY.stem), features(FOOTBALL_HOLISTIC.stem)

    def angle(u: np.ndarray, v: np.ndarray) -> float:
        cos = np.sum(u * v, -1) / np.linalg.norm(u, axis=-1) / np.linalg.norm(v, axis=-1)
        return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))).mean())

    assert angle(a.elbow - a.shoulder, b.elbow - b.shoulder) <= PAIR_MAX_DEG
    assert angle(a.wrist - a.elbow, b.wrist - b.elbow) <= PAIR_MAX_DEG


@needs_data
@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize(
    "damage", ["one_pixel", "huge", "zeros", "same_shoulders", "hands_collapsed"]
)
def test_degenerate_2d_keypoints_are_lifted_quietly_or_refused(damage: str, tmp_path: Path) -> None:
    """Damaged 2D-only frames (all points at one pixel, 1e9 px, zeros, coincident
    shoulders, collapsed hands): the lift warns about nothing and returns no inf, or the
    reader refuses the file with a project error."""
    pose = _load(WHOLEBODY)
    data = np.ma.getdata(pose.body.data).copy()
    frames = slice(3, 9)
    if damage == "one_pixel":
        data[frames] = data[frames][:, :, :1]
    elif damage == "huge":
        data[frames] *= 1e9
    elif damage == "zeros":
        data[frames] = 0.0
    elif damage == "same_shoulders":
        data[frames, :, 5] = data[frames, :, 6]
    else:
        data[frames, :, 91:133] = data[frames, :, 91:92]
    pose.body.data = np.ma.masked_array(data, mask=np.zeros(data.shape, dtype=bool))
    path = _write(pose, tmp_path / f"{damage}.pose")
    try:
        obs = PoseFileObserver(str(path)).observe(damage)
    except InputError:
        return
    for name in ("init_body_3d", "init_hand_3d", "hand_local_3d"):
        value = getattr(obs, name)
        assert value is None or not np.isinf(value).any(), name
