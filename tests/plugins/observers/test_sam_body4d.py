"""The sam_body4d observer: SAM-Body4D's mhr_params/<frame>_data.npz layout, built from the
real SAM 3D Body files and from synthetic people, read back."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from retarget_framework.errors import InputError
from retarget_plugins.observers.mhr70 import BODY_FROM_MHR70, HAND_FROM_MHR70
from retarget_plugins.observers.sam3d_body.observer import Sam3dBodyObserver
from retarget_plugins.observers.sam_body4d import SamBody4dObserver, read_validity

SAMPLES = Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "sam3d_body"
SAMPLE_FOCAL_PX = 2535.266  # [px] see test_sam3d_body
SAMPLE_IMAGE_SIZE = [1920, 890]  # [px]


def _samples() -> list[dict]:
    out = []
    for i in range(4):
        with np.load(SAMPLES / f"img_subj0{i}.npz", allow_pickle=False) as f:
            out.append({k: f[k] for k in f.files if k != "pred_vertices"})
    return out


def write_body4d(root: Path, frames: list[list[dict] | None], ids: list[list[int]] | None) -> Path:
    """SAM-Body4D's layout: mhr_params/<%08d>_data.npz (pickled list or None) [+ _id.npz]."""
    out = root / "mhr_params"
    out.mkdir(parents=True)
    for t, people in enumerate(frames):
        data = None if people is None else np.array([*people, None], dtype=object)[:-1]
        np.savez_compressed(out / f"{t:08d}_data.npz", data=data)
        if ids is not None:
            np.savez_compressed(out / f"{t:08d}_id.npz", data=None if people is None else ids[t])
    return root


def _synthetic(rng: np.random.Generator, shift: float) -> dict:
    kp3d = rng.normal(scale=0.3, size=(70, 3))
    cam_t = np.array([shift, 0.0, 4.0])
    cam = kp3d + cam_t
    kp2d = 800.0 * cam[:, :2] / cam[:, 2:] + np.array([320.0, 240.0])
    return {
        "pred_keypoints_3d": kp3d,
        "pred_keypoints_2d": kp2d,
        "pred_cam_t": cam_t,
        "focal_length": np.float32(800.0),
        "mask": None,
    }


def test_layout_from_the_real_files_reads_back(tmp_path: Path) -> None:
    people = _samples()
    frames: list[list[dict] | None] = [[people[0]], [people[1]], None, [people[2]], [people[3]]]
    root = write_body4d(tmp_path / "clip", frames, ids=[[1]] * 5)
    obs = SamBody4dObserver(
        str(root), allow_pickle=True, focal_px=SAMPLE_FOCAL_PX, image_size=SAMPLE_IMAGE_SIZE
    ).observe("clip")
    assert obs.sources == ("sam_body4d",) and obs.frames == 5
    assert obs.valid.tolist() == [True, True, False, True, True]
    assert obs.init_body_3d is None and obs.hand_local_3d is None  # 2D and validity only
    assert obs.body_2d is not None and obs.hand_2d is not None and obs.hand_2d_conf is not None
    for t, i in ((0, 0), (1, 1), (3, 2), (4, 3)):
        kp2d = people[i]["pred_keypoints_2d"].astype(float)
        np.testing.assert_array_equal(obs.body_2d[t], kp2d[BODY_FROM_MHR70])
        np.testing.assert_array_equal(obs.hand_2d[t], kp2d[HAND_FROM_MHR70])
    assert obs.hand_2d_conf[2].max() == 0 and obs.hand_2d_conf[0].min() == 1
    # The same directory through sam3d_body gives the same keypoints and the 3D on top.
    framewise = Sam3dBodyObserver(
        str(root), allow_pickle=True, focal_px=SAMPLE_FOCAL_PX, image_size=SAMPLE_IMAGE_SIZE
    ).observe("clip")
    np.testing.assert_array_equal(framewise.body_2d, obs.body_2d)
    assert framewise.init_params["mhr_model_params"].shape == (5, 204)


def test_pickled_layout_is_refused_without_allow_pickle(tmp_path: Path) -> None:
    root = write_body4d(tmp_path / "clip", [[_samples()[0]]], ids=None)
    with pytest.raises(InputError, match=r"00000000_data\.npz.*observer\.allow_pickle=true"):
        SamBody4dObserver(str(root), focal_px=SAMPLE_FOCAL_PX, image_size=SAMPLE_IMAGE_SIZE)


def test_person_selection_by_object_id(tmp_path: Path, rng: np.random.Generator) -> None:
    a = [_synthetic(rng, -0.5) for _ in range(4)]
    b = [_synthetic(rng, +0.5) for _ in range(4)]
    frames: list[list[dict] | None] = [[a[0], b[0]], [b[1], a[1]], [b[2]], [a[3], b[3]]]
    ids = [[1, 2], [2, 1], [2], [1, 2]]
    root = write_body4d(tmp_path / "two", frames, ids)
    with pytest.raises(InputError, match=r"2 people in this frame \(object ids \[1, 2\]\)"):
        SamBody4dObserver(str(root), allow_pickle=True, image_size=[640, 480])
    obs = SamBody4dObserver(str(root), allow_pickle=True, image_size=[640, 480], person_id=1)
    o = obs.observe("two")
    assert o.valid.tolist() == [True, True, False, True]
    assert o.body_2d is not None
    for t in (0, 1, 3):
        np.testing.assert_allclose(o.body_2d[t], a[t]["pred_keypoints_2d"][BODY_FROM_MHR70])
    np.testing.assert_allclose(o.intrinsics[0, 0], 800.0)


def test_validity_file_formats(tmp_path: Path, rng: np.random.Generator) -> None:
    root = write_body4d(tmp_path / "v", [[_synthetic(rng, 0.0)] for _ in range(4)], [[1]] * 4)
    occ = tmp_path / "occ.json"
    occ.write_text(json.dumps({"1": [1, 0, 1, 1], "2": [0, 0, 0, 0]}))
    obs = SamBody4dObserver(
        str(root), allow_pickle=True, image_size=[640, 480], validity=str(occ), person_id=1
    ).observe("v")
    assert obs.valid.tolist() == [True, False, True, True]
    assert obs.body_2d_conf is not None and obs.body_2d_conf[1].max() == 0
    assert any("marked invalid" in n for n in obs.notes)
    np.savez(tmp_path / "valid.npz", valid=np.array([1, 1, 0, 1]))
    assert read_validity(tmp_path / "valid.npz", 4, None).tolist() == [True, True, False, True]
    np.save(tmp_path / "valid.npy", np.array([0, 1, 1, 1]))
    assert read_validity(tmp_path / "valid.npy", 4, None).tolist() == [False, True, True, True]
    with pytest.raises(InputError, match=r"occ\.json holds flags for objects '1', '2'"):
        read_validity(occ, 4, None)
    with pytest.raises(InputError, match="has 3 flags, but the sequence has 4 frames"):
        (tmp_path / "short.json").write_text("[1, 1, 1]")
        read_validity(tmp_path / "short.json", 4, None)
    with pytest.raises(InputError, match="only 0 and 1"):
        (tmp_path / "bad.json").write_text("[1, 2, 1, 1]")
        read_validity(tmp_path / "bad.json", 4, None)


def test_no_person_in_any_frame(tmp_path: Path) -> None:
    root = write_body4d(tmp_path / "nobody", [None, None, None], ids=None)
    with pytest.raises(InputError, match=r"nobody: no frame among 3 file\(s\) holds a person"):
        SamBody4dObserver(str(root), allow_pickle=True, image_size=[640, 480], focal_px=800.0)


def test_missing_key_inside_the_pickled_list(tmp_path: Path, rng: np.random.Generator) -> None:
    person = _synthetic(rng, 0.0)
    del person["pred_keypoints_2d"]
    root = write_body4d(tmp_path / "bad", [[_synthetic(rng, 0.0)], [person]], ids=None)
    with pytest.raises(
        InputError, match=r"00000001_data\.npz: missing key\(s\) \['pred_keypoints_2d'\]"
    ):
        SamBody4dObserver(str(root), allow_pickle=True, image_size=[640, 480])
