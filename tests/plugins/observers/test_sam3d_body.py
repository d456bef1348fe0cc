"""The sam3d_body observer on the real SAM 3D Body files and on synthetic layouts."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.types import BODY_KEYPOINTS, LEFT, RIGHT
from retarget_plugins.observers.mhr70 import (
    BODY_FROM_MHR70,
    HAND_FROM_MHR70,
    MHR70_NAMES,
)
from retarget_plugins.observers.sam3d_body.camera import fit_pinhole, reprojection_error_px
from retarget_plugins.observers.sam3d_body.observer import Sam3dBodyObserver

SAMPLES = Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "sam3d_body"
# Intrinsics of the four sample images (MoGe2 focal; principal point at the image centre).
# The files store neither: these are the least-squares values of their own 2D/3D keypoints
# (fit_pinhole), rounded — the reprojection check below is therefore not circular.
SAMPLE_FOCAL_PX = 2535.266  # [px]
SAMPLE_IMAGE_SIZE = [1920, 890]  # [px]
REPROJECTION_TOL_PX = 1e-3  # SAM 3D Body's own float32 projection reproduces to ~1e-4 px
EXACT = 1e-9


def _person(rng: np.random.Generator, focal: float = 1000.0, size=(640, 480)) -> dict:
    """A self-consistent synthetic SAM 3D Body person dict (kp2d = projection of kp3d + t)."""
    kp3d = rng.normal(scale=0.3, size=(70, 3))
    cam_t = np.array([0.1, -0.2, 3.0]) + rng.normal(scale=0.05, size=3)
    cam = kp3d + cam_t
    kp2d = focal * cam[:, :2] / cam[:, 2:] + np.array(size) / 2.0
    return {
        "pred_keypoints_3d": kp3d.astype(np.float32),
        "pred_keypoints_2d": kp2d.astype(np.float32),
        "pred_cam_t": cam_t.astype(np.float32),
        "focal_length": np.float32(focal),
        "pred_joint_coords": rng.normal(size=(127, 3)).astype(np.float32),
        "mhr_model_params": rng.normal(size=204).astype(np.float32),
        "shape_params": rng.normal(size=45).astype(np.float32),
        "mask": np.zeros((size[1], size[0], 1), dtype=np.uint8),
    }


def _write_frames(directory: Path, persons: list[dict]) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    for t, person in enumerate(persons):
        np.savez(directory / f"frame_{t:04d}.npz", **person)
    return directory


@pytest.fixture(scope="module")
def samples() -> Sam3dBodyObserver:
    return Sam3dBodyObserver(
        str(SAMPLES), focal_px=SAMPLE_FOCAL_PX, image_size=SAMPLE_IMAGE_SIZE, fps=25.0
    )


def test_mhr70_layout_maps_by_name() -> None:
    assert len(MHR70_NAMES) == 70 and len(set(MHR70_NAMES)) == 70
    for name, idx in zip(BODY_KEYPOINTS, BODY_FROM_MHR70, strict=True):
        assert MHR70_NAMES[idx] == name.replace("_", "-")
    # formats.md §1.6's OpenPose-order tables.
    assert HAND_FROM_MHR70[RIGHT].tolist() == [41, 24, 23, 22, 21, 28, 27, 26, 25, 32, 31, 30,
                                                29, 36, 35, 34, 33, 40, 39, 38, 37]  # fmt: skip
    assert HAND_FROM_MHR70[LEFT].tolist() == [62, 45, 44, 43, 42, 49, 48, 47, 46, 53, 52, 51,
                                               50, 57, 56, 55, 54, 61, 60, 59, 58]  # fmt: skip


def test_real_files_reproject_onto_their_2d_keypoints(samples: Sam3dBodyObserver) -> None:
    obs = samples.observe("sam3d_body")
    assert obs.frames == 4 and obs.valid.all() and obs.fps == 25.0
    assert obs.image_size == (1920, 890)
    err = reprojection_error_px(samples.frames, obs.intrinsics)
    assert err.shape == (4, 70)
    assert float(err.max()) < REPROJECTION_TOL_PX
    # The same through the observations: body and hand 2D = projected init 3D.
    K = obs.intrinsics
    assert obs.init_body_3d is not None and obs.body_2d is not None
    uvw = obs.init_body_3d @ K.T
    np.testing.assert_allclose(uvw[..., :2] / uvw[..., 2:], obs.body_2d, atol=REPROJECTION_TOL_PX)
    assert obs.init_hand_3d is not None and obs.hand_2d is not None
    uvw = obs.init_hand_3d @ K.T
    np.testing.assert_allclose(uvw[..., :2] / uvw[..., 2:], obs.hand_2d, atol=REPROJECTION_TOL_PX)
    assert not obs.notes


def test_real_files_give_camera_frame_geometry(samples: Sam3dBodyObserver) -> None:
    obs = samples.observe("sam3d_body")
    body = obs.init_body_3d
    assert body is not None
    k = {name: i for i, name in enumerate(BODY_KEYPOINTS)}
    # OpenCV axes: people stand upright (y down: head above hips), about 7-8.5 m away.
    assert np.all(body[:, k["nose"], 1] < body[:, k["left_hip"], 1])
    assert np.all((body[..., 2] > 6.5) & (body[..., 2] < 9.0))
    shoulder_width = np.linalg.norm(
        body[:, k["left_shoulder"]] - body[:, k["right_shoulder"]], axis=1
    )
    assert np.all((shoulder_width > 0.2) & (shoulder_width < 0.45))  # [m] shoulder joint centres
    # Hand landmark 0 is the body's wrist (the same MHR70 point).
    assert obs.init_hand_3d is not None
    np.testing.assert_array_equal(obs.init_hand_3d[:, LEFT, 0], body[:, k["left_wrist"]])
    np.testing.assert_array_equal(obs.init_hand_3d[:, RIGHT, 0], body[:, k["right_wrist"]])
    params = obs.init_params
    assert params["mhr_model_params"].shape == (4, 204)
    assert params["joint_coords_camera"].shape == (4, 127, 3)
    # formats.md: model params 30-49 (the 20 arm DoFs) equal body_pose_params 24-43.
    np.testing.assert_array_equal(
        params["mhr_model_params"][:, 30:50], params["body_pose_params"][:, 24:44]
    )
    np.testing.assert_allclose(params["cam_t"][0], [-2.527839, 1.1784937, 8.265865], atol=1e-6)


def test_pinhole_fit_recovers_the_sample_intrinsics(samples: Sam3dBodyObserver) -> None:
    frames = samples.frames
    pts = np.stack([p["pred_keypoints_3d"] + p["pred_cam_t"] for p in frames.persons if p])
    pix = np.stack([p["pred_keypoints_2d"] for p in frames.persons if p])
    f, cx, cy = fit_pinhole(pts.reshape(-1, 3), pix.reshape(-1, 2))
    assert abs(f - SAMPLE_FOCAL_PX) < 0.01 and abs(cx - 960) < 0.01 and abs(cy - 445) < 0.01


def test_missing_intrinsics_error_says_what_to_set() -> None:
    with pytest.raises(InputError) as info:
        Sam3dBodyObserver(str(SAMPLES))
    message = str(info.value)
    assert "observer.focal_px" in message and "observer.image_size" in message
    assert "2535.27" in message and "image_size=[1920,890]" in message


def test_synthetic_round_trip_uses_file_focal_and_mask_size(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    persons = [_person(rng) for _ in range(5)]
    directory = _write_frames(tmp_path / "clip", persons)
    obs = Sam3dBodyObserver(str(directory)).observe("clip")
    assert obs.image_size == (640, 480)
    np.testing.assert_allclose(obs.intrinsics, [[1000, 0, 320], [0, 1000, 240], [0, 0, 1]])
    assert obs.init_body_3d is not None and obs.body_2d is not None
    for t, person in enumerate(persons):
        cam = person["pred_keypoints_3d"].astype(float) + person["pred_cam_t"].astype(float)
        np.testing.assert_allclose(obs.init_body_3d[t], cam[BODY_FROM_MHR70], atol=EXACT)
        np.testing.assert_allclose(
            obs.body_2d[t], person["pred_keypoints_2d"][BODY_FROM_MHR70], atol=EXACT
        )
    assert obs.init_params["focal_length"].tolist() == [1000.0] * 5
    assert obs.init_params["shape_params"].shape == (5, 45)


def test_frame_gaps_become_invalid_frames(tmp_path: Path, rng: np.random.Generator) -> None:
    directory = tmp_path / "gaps"
    directory.mkdir()
    for t in (3, 4, 6):  # frame numbers 3, 4, 6: frame 5 is missing
        np.savez(directory / f"{t:06d}.npz", **_person(rng))
    obs = Sam3dBodyObserver(str(directory)).observe("gaps")
    assert obs.valid.tolist() == [True, True, False, True]
    assert obs.init_body_3d is not None and np.isnan(obs.init_body_3d[2]).all()
    assert obs.body_2d_conf is not None and obs.body_2d_conf[2].max() == 0
    assert any("frame number(s) have no file" in n for n in obs.notes)


def test_wrong_focal_is_noted(tmp_path: Path, rng: np.random.Generator) -> None:
    directory = _write_frames(tmp_path / "c", [_person(rng) for _ in range(2)])
    obs = Sam3dBodyObserver(str(directory), focal_px=1200.0).observe("c")
    assert any("focal length or image size may be wrong" in n for n in obs.notes)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda p: p.pop("pred_cam_t"), r"frame_0001\.npz: missing key\(s\) \['pred_cam_t'\]"),
        (
            lambda p: p.update(pred_keypoints_2d=np.zeros((17, 2))),
            r"frame_0001\.npz\['pred_keypoints_2d'\] has shape \(17, 2\), expected \(70, 2\)",
        ),
        (
            lambda p: p["pred_keypoints_3d"].__setitem__((5, 1), np.nan),
            r"frame_0001\.npz\['pred_keypoints_3d'\] contains NaN",
        ),
        (lambda p: p.update(pred_cam_t=np.array([0, 0, -3.0])), "behind the camera"),
    ],
)
def test_bad_files_name_the_file_and_the_problem(
    tmp_path: Path, rng: np.random.Generator, edit, match: str
) -> None:
    persons = [_person(rng) for _ in range(3)]
    edit(persons[1])
    directory = _write_frames(tmp_path / "bad", persons)
    with pytest.raises(InputError, match=match):
        Sam3dBodyObserver(str(directory))


def test_empty_directory_and_bad_options(tmp_path: Path, rng: np.random.Generator) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no SAM 3D Body outputs found"):
        Sam3dBodyObserver(str(tmp_path / "empty"))
    with pytest.raises(InputError, match="is not a directory"):
        Sam3dBodyObserver(str(tmp_path / "absent"))
    directory = _write_frames(tmp_path / "ok", [_person(rng)])
    with pytest.raises(ConfigError, match=r"observer\.fps"):
        Sam3dBodyObserver(str(directory), fps=0.0)
    with pytest.raises(ConfigError, match=r"observer\.image_size"):
        Sam3dBodyObserver(str(directory), image_size=[640])


def test_missing_key_fails_the_cli_without_outputs(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    persons = [_person(rng) for _ in range(2)]
    persons[0].pop("pred_keypoints_3d")
    directory = _write_frames(tmp_path / "clip", persons)
    out = tmp_path / "out"
    proc = subprocess.run(
        [
            "retarget",
            "+robot=haier_s01",
            "+solver=pinocchio",
            "observer=sam3d_body",
            f"observer.path={directory}",
            f"output.dir={out}",
            f"hydra.run.dir={tmp_path / 'hydra'}",
            "progress=false",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert proc.returncode != 0
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, proc.stderr
    assert "frame_0000.npz" in errors[0] and "missing key(s) ['pred_keypoints_3d']" in errors[0]
    assert "Traceback" not in proc.stderr
    assert not out.exists()
