"""The pose_file observer on the two real Holistic .pose files and on layouts written here
(reduced Holistic, OpenPose, broken files)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from pose_format import Pose
from pose_format.utils.generic import reduce_holistic

from retarget_framework.errors import InputError
from retarget_framework.types import BODY_KEYPOINTS, LEFT, RIGHT
from retarget_plugins.observers.pose_file import PoseFileObserver, read_pose_file

POSES = Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "pose"
FILE_A = POSES / "sign_hand_estimation_a.pose"
FILE_B = POSES / "sign_hand_estimation_b.pose"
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


def test_reduced_layout_gives_2d_evidence_only(tmp_path: Path) -> None:
    path = _write(reduce_holistic(_load(FILE_A)), tmp_path / "reduced.pose")
    pf = read_pose_file(path)
    assert pf.layout == "holistic (reduced)" and pf.world_m is None
    obs = PoseFileObserver(str(path)).observe("reduced")
    assert obs.init_body_3d is None and obs.hand_local_3d is None
    assert np.all(obs.body_2d_conf[:, K["nose"]] == 0)  # the reduced layout drops the face
    assert np.isfinite(obs.body_2d[:, K["neck"]]).all()  # the shoulder midpoint
    assert (obs.hand_2d_conf[..., 0] > 0).any()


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
    assert obs.init_body_3d is None
    np.testing.assert_allclose(obs.body_2d[:, K["left_wrist"]], [[410, 400]] * T)
    assert np.all(obs.body_2d_conf[:, K["neck"]] == 0)  # BODY_25's neck was not set
    assert np.all(obs.hand_2d_conf[:, RIGHT] == 1) and np.all(obs.hand_2d_conf[:, LEFT] == 0)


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
