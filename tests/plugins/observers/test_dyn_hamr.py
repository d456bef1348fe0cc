"""The dyn_hamr observer: track_preds keypoint JSONs and world results, built from the real
SAM 3D Body hands and from synthetic hands, read back."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.types import LEFT, RIGHT
from retarget_plugins.observers.dyn_hamr import DynHamrObserver, find_results
from retarget_plugins.observers.sam3d_body.observer import Sam3dBodyObserver

SAMPLES = Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "sam3d_body"
SAMPLE_FOCAL_PX = 2535.266  # [px] see test_sam3d_body
SAMPLE_IMAGE_SIZE = [1920, 890]  # [px]
EXACT = 1e-9


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def write_dyn_hamr(
    root: Path,
    seq: str,
    hand_2d: np.ndarray,  # (T, 2, 21, 2) px
    conf: np.ndarray,  # (T, 2, 21); a hand with all-zero conf is not written
    joints_world: np.ndarray | None = None,  # (T, 2, 21, 3)
    cam_R: np.ndarray | None = None,  # (T, 3, 3) world -> camera
    cam_t: np.ndarray | None = None,  # (T, 3)
    intrins: np.ndarray | None = None,  # (4,)
    nested: bool = False,
) -> Path:
    """Dyn-HaMR's layout: track_preds/<seq>/<tid>/<%06d>_keypoints.json + world results."""
    T = hand_2d.shape[0]
    for side, tid in ((LEFT, "000"), (RIGHT, "001")):
        folder = root / "track_preds" / seq / tid
        folder.mkdir(parents=True)
        for t in range(T):
            if conf[t, side].max() == 0:
                continue
            points = np.concatenate([hand_2d[t, side], conf[t, side, :, None]], axis=1)
            flat = points.tolist() if nested else points.reshape(-1).tolist()
            (folder / f"{t:06d}_keypoints.json").write_text(
                json.dumps({"people": [{"pose_keypoints_2d": flat}]})
            )
    results: dict[str, np.ndarray] = {
        "is_right": np.array([[0] * T, [1] * T]),
        "pose_body": np.zeros((2, T, 15, 3)),
        "betas": np.zeros((2, 10)),
        "trans": np.zeros((2, T, 3)),
        "root_orient": np.zeros((2, T, 3)),
    }
    if intrins is not None:
        results["intrins"] = np.tile(intrins, (T, 1))
    if joints_world is not None:
        results["joints"] = joints_world.transpose(1, 0, 2, 3)
        results["cam_R"] = np.broadcast_to(cam_R, (2, T, 3, 3)).copy()
        results["cam_t"] = np.broadcast_to(cam_t, (2, T, 3)).copy()
    out = root / "opt"
    out.mkdir()
    np.savez(out / f"{seq}_000120_world_results.npz", **results)
    np.savez(
        out / f"{seq}_000060_world_results.npz",
        **{**results, "is_right": results["is_right"][::-1]},
    )
    return root


def test_layout_from_the_real_hands_reads_back(tmp_path: Path, rng: np.random.Generator) -> None:
    body = Sam3dBodyObserver(
        str(SAMPLES), focal_px=SAMPLE_FOCAL_PX, image_size=SAMPLE_IMAGE_SIZE
    ).observe("sam3d_body")
    assert body.hand_2d is not None and body.init_hand_3d is not None
    T = body.frames
    conf = rng.uniform(0.3, 1.0, size=(T, 2, 21))
    conf[1, LEFT] = 0.0  # the left hand is not seen in frame 1
    # Dyn-HaMR's world frame: an arbitrary rigid transform of the camera frame.
    R, t = _rotation(rng), np.array([0.3, -1.0, 2.0])
    world = (body.init_hand_3d - t) @ R  # camera = R·world + t
    write_dyn_hamr(
        tmp_path, "clip", body.hand_2d, conf, world, R, t,
        intrins=np.array([SAMPLE_FOCAL_PX, SAMPLE_FOCAL_PX, 960.0, 445.0]),
    )  # fmt: skip
    obs = DynHamrObserver(str(tmp_path), image_size=SAMPLE_IMAGE_SIZE).observe("clip")
    assert obs.sources == ("dyn_hamr",) and obs.frames == T and obs.valid.all()
    assert obs.body_2d is None and obs.init_body_3d is None
    assert obs.hand_2d is not None and obs.hand_2d_conf is not None
    seen = conf.max(axis=2) > 0
    np.testing.assert_allclose(obs.hand_2d[seen], body.hand_2d[seen], atol=EXACT)
    np.testing.assert_allclose(obs.hand_2d_conf, conf, atol=EXACT)
    assert obs.hand_local_3d is not None and obs.hand_local_conf is not None
    expected_local = body.init_hand_3d - body.init_hand_3d[:, :, :1]
    np.testing.assert_allclose(obs.hand_local_3d, expected_local, atol=1e-6)
    assert obs.hand_local_conf.tolist() == seen.astype(float).tolist()
    np.testing.assert_allclose(obs.intrinsics, body.intrinsics)
    assert obs.init_params["mano_pose_body"].shape == (T, 2, 45)


def test_highest_iteration_results_are_chosen(tmp_path: Path, rng: np.random.Generator) -> None:
    T = 3
    write_dyn_hamr(tmp_path, "s", rng.uniform(0, 500, (T, 2, 21, 2)), np.ones((T, 2, 21)))
    assert find_results(tmp_path, "s") == tmp_path / "opt" / "s_000120_world_results.npz"


def test_without_exported_joints_the_gap_is_stated(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    T = 4
    hand_2d = rng.uniform(0, 500, (T, 2, 21, 2))
    conf = np.ones((T, 2, 21))
    conf[:, RIGHT, 3] = 0.2  # below min_conf: dropped
    write_dyn_hamr(tmp_path, "s", hand_2d, conf, nested=True)
    obs = DynHamrObserver(str(tmp_path), image_size=[640, 480], focal_px=500.0, min_conf=0.4)
    o = obs.observe("s")
    assert o.hand_local_3d is None and o.hand_local_conf is None
    assert any("MANO" in n and "'joints'" in n for n in o.notes)
    assert o.hand_2d_conf is not None and o.hand_2d_conf[:, RIGHT, 3].max() == 0
    np.testing.assert_allclose(o.hand_2d, hand_2d, atol=EXACT)  # nested JSON reads alike


def test_frames_beyond_results_and_missing_inputs(tmp_path: Path, rng: np.random.Generator) -> None:
    T = 3
    write_dyn_hamr(tmp_path, "s", rng.uniform(0, 500, (T, 2, 21, 2)), np.ones((T, 2, 21)))
    with pytest.raises(InputError, match="does not save the image size"):
        DynHamrObserver(str(tmp_path), focal_px=500.0)
    with pytest.raises(InputError, match=r"observer\.focal_px"):
        DynHamrObserver(str(tmp_path), image_size=[640, 480])
    with pytest.raises(InputError, match=r"covers 3 frames, but observer\.frames=5"):
        DynHamrObserver(str(tmp_path), image_size=[640, 480], focal_px=500.0, frames=5)
    with pytest.raises(InputError, match="no sequence 'other'"):
        DynHamrObserver(str(tmp_path), sequence="other", image_size=[640, 480], focal_px=500.0)
    only_2d = DynHamrObserver(
        str(tmp_path), image_size=[640, 480], focal_px=500.0, results="none", frames=6
    ).observe("s")
    assert only_2d.frames == 6 and only_2d.valid.tolist() == [True] * 3 + [False] * 3


def test_bad_keypoint_files_name_the_file(tmp_path: Path, rng: np.random.Generator) -> None:
    T = 2
    write_dyn_hamr(tmp_path, "s", rng.uniform(0, 500, (T, 2, 21, 2)), np.ones((T, 2, 21)))
    bad = tmp_path / "track_preds" / "s" / "001" / "000001_keypoints.json"
    bad.write_text(json.dumps({"people": [{"pose_keypoints_2d": [1.0] * 60}]}))
    with pytest.raises(InputError, match=r"001/000001_keypoints\.json: pose_keypoints_2d has 60"):
        DynHamrObserver(str(tmp_path), image_size=[640, 480], focal_px=500.0)
    bad.write_text("{not json")
    with pytest.raises(InputError, match=r"000001_keypoints\.json: not valid JSON"):
        DynHamrObserver(str(tmp_path), image_size=[640, 480], focal_px=500.0)


def test_no_hand_anywhere(tmp_path: Path) -> None:
    for tid in ("000", "001"):
        folder = tmp_path / "track_preds" / "s" / tid
        folder.mkdir(parents=True)
        (folder / "000000_keypoints.json").write_text(json.dumps({"people": []}))
    with pytest.raises(InputError, match="no hand found in any frame"):
        DynHamrObserver(str(tmp_path), image_size=[640, 480], focal_px=500.0, results="none")
    (tmp_path / "track_preds" / "t" / "000").mkdir(parents=True)
    with pytest.raises(ConfigError, match=r"several sequences; choose observer\.sequence"):
        DynHamrObserver(str(tmp_path), image_size=[640, 480], focal_px=500.0)
