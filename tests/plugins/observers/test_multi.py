"""observer=paper / observer=multi: Hydra composition and the merge of real-file layouts."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_module

from retarget_framework.api import instantiate_observer
from retarget_framework.errors import ConfigError, InputError
from retarget_framework.plugins import register_configs
from retarget_framework.types import LEFT, RIGHT
from retarget_plugins.observers.dyn_hamr import DynHamrObserver
from retarget_plugins.observers.mhr70 import HAND_FROM_MHR70
from retarget_plugins.observers.multi import MultiObserver
from retarget_plugins.observers.sam3d_body.observer import Sam3dBodyObserver
from retarget_plugins.observers.sam_body4d import SamBody4dObserver

SAMPLES = Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "sam3d_body"
SAMPLE_FOCAL_PX = 2535.266  # [px] see test_sam3d_body
IMAGE = "[1920,890]"  # [px]


def _layouts(root: Path, body4d_frames: int = 4, hand_frames: int = 4) -> dict[str, Path]:
    """The paper's three tools' directories, built from the four real SAM 3D Body files."""
    people = []
    for i in range(4):
        with np.load(SAMPLES / f"img_subj0{i}.npz", allow_pickle=False) as f:
            people.append({k: f[k] for k in f.files if k != "pred_vertices"})
    framewise = root / "sam3d" / "clip"
    framewise.mkdir(parents=True)
    for t, person in enumerate(people):
        np.savez(framewise / f"{t:06d}.npz", **person)
    b4d = root / "b4d" / "clip" / "mhr_params"
    b4d.mkdir(parents=True)
    for t in range(body4d_frames):
        person = dict(people[t % 4])
        # SAM-Body4D's smoothed keypoints differ a little from the frame-wise ones.
        person["pred_keypoints_2d"] = person["pred_keypoints_2d"] + np.float32(2.0)
        np.savez(b4d / f"{t:08d}_data.npz", data=np.array([person, None], dtype=object)[:1])
    hands = root / "dynhamr" / "track_preds" / "clip"
    for tid, mhr in (("000", HAND_FROM_MHR70[LEFT]), ("001", HAND_FROM_MHR70[RIGHT])):
        (hands / tid).mkdir(parents=True)
        for t in range(hand_frames):
            kp = people[t % 4]["pred_keypoints_2d"][mhr].astype(float)
            points = np.concatenate([kp + 1.0, np.full((21, 1), 0.9)], axis=1)
            (hands / tid / f"{t:06d}_keypoints.json").write_text(
                json.dumps({"people": [{"pose_keypoints_2d": points.reshape(-1).tolist()}]})
            )
    return {"sam3d_body": framewise, "sam_body4d": b4d.parent, "dyn_hamr": root / "dynhamr"}


def _compose(overrides: list[str]):
    register_configs()
    with initialize_config_module("retarget_conf", version_base="1.3"):
        return compose("config", overrides=overrides)


def _paper(paths: dict[str, Path], *extra: str) -> list[str]:
    return [
        "observer=paper",
        *(f"observer.sources.{name}.path={path}" for name, path in paths.items()),
        f"observer.image_size={IMAGE}",
        f"observer.focal_px={SAMPLE_FOCAL_PX}",
        "observer.allow_pickle=true",
        "observer.fps=25",
        *extra,
    ]


def test_paper_preset_composes_three_sources_in_priority_order(tmp_path: Path) -> None:
    cfg = _compose(_paper(_layouts(tmp_path)))
    assert list(cfg.observer.sources) == ["sam3d_body", "sam_body4d", "dyn_hamr"]
    # Shared options reach every source; a source's own override wins.
    assert cfg.observer.sources.dyn_hamr.image_size == [1920, 890]
    assert cfg.observer.sources.sam_body4d.allow_pickle is True
    cfg = _compose(_paper(_layouts(tmp_path / "b"), "observer.sources.dyn_hamr.fps=50"))
    assert cfg.observer.sources.sam3d_body.fps == 25 and cfg.observer.sources.dyn_hamr.fps == 50


def test_paper_sources_merge_by_frame_index(tmp_path: Path) -> None:
    observer = instantiate_observer(_compose(_paper(_layouts(tmp_path))).observer)
    assert isinstance(observer, MultiObserver)
    assert isinstance(observer.sources["sam3d_body"], Sam3dBodyObserver)
    assert isinstance(observer.sources["sam_body4d"], SamBody4dObserver)
    assert isinstance(observer.sources["dyn_hamr"], DynHamrObserver)
    assert observer.sequences() == ["clip"]
    obs = observer.observe("clip")
    assert obs.sources == ("sam3d_body", "sam_body4d", "dyn_hamr")
    assert obs.frames == 4 and obs.valid.all() and obs.fps == 25.0
    framewise = observer.sources["sam3d_body"].observe("clip")
    # Body 2D: the mean of frame-wise and the (+2 px) video-level keypoints.
    assert obs.body_2d is not None and framewise.body_2d is not None
    np.testing.assert_allclose(obs.body_2d, framewise.body_2d + 1.0, atol=1e-4)
    # Hands: Dyn-HaMR's (+1 px, confidence 0.9), not the body model's.
    assert obs.hand_2d is not None and framewise.hand_2d is not None
    assert obs.hand_2d_conf is not None
    np.testing.assert_allclose(obs.hand_2d, framewise.hand_2d + 1.0, atol=1e-4)
    np.testing.assert_allclose(obs.hand_2d_conf, 0.9)
    np.testing.assert_allclose(obs.hand_2d[:, LEFT, 0], framewise.body_2d[:, 6] + 1.0, atol=1e-4)
    assert obs.init_body_3d is framewise.init_body_3d
    assert "mhr_model_params" in obs.init_params
    assert any("dyn_hamr: no wrist-local 3D hands" in n for n in obs.notes)


def test_mismatched_frame_counts_fail_at_construction(tmp_path: Path) -> None:
    paths = _layouts(tmp_path, body4d_frames=6)
    with pytest.raises(InputError) as info:
        instantiate_observer(_compose(_paper(paths)).observer)
    message = str(info.value)
    for part in ("sam3d_body: 4 frames", "sam_body4d: 6 frames", "dyn_hamr: 4 frames"):
        assert part in message
    observer = instantiate_observer(_compose(_paper(paths, "observer.align=truncate")).observer)
    obs = observer.observe("clip")
    assert obs.frames == 4
    assert any("observer.align=truncate: kept the first 4 frames" in n for n in obs.notes)


def test_a_source_can_be_dropped(tmp_path: Path) -> None:
    paths = _layouts(tmp_path)
    del paths["sam_body4d"]
    overrides = [*_paper(paths), "~observer/paper_source@observer.sources.sam_body4d"]
    cfg = _compose(overrides)
    assert list(cfg.observer.sources) == ["sam3d_body", "dyn_hamr"]
    obs = instantiate_observer(cfg.observer).observe("clip")
    assert obs.sources == ("sam3d_body", "dyn_hamr")


def test_multi_needs_sources() -> None:
    with pytest.raises(ConfigError, match="at least one source"):
        MultiObserver(sources={})
    with pytest.raises(ConfigError, match="_target_"):
        MultiObserver(sources={"x": {"path": "y"}})  # type: ignore[dict-item]


def test_multi_builds_any_combination_from_the_command_line() -> None:
    cfg = _compose(
        [
            "observer=multi",
            "+observer@observer.sources.body=sam3d_body",
            "+observer@observer.sources.hands=dyn_hamr",
            "observer.sources.body.path=/x",
        ]
    )
    assert list(cfg.observer.sources) == ["body", "hands"]
    assert cfg.observer.sources.hands._target_.endswith("DynHamrObserver")
    assert cfg.observer.sources.body.path == "/x"
