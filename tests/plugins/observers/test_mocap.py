"""The mocap observer: layouts, readers, normalisation, both camera modes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mocap_data import demo_observations, layout_joints, named_points, write_bvh
from scipy.spatial.transform import Rotation

from retarget_framework.api import Retargeter, compose
from retarget_framework.errors import ConfigError, InputError
from retarget_framework.plugins import ConfigEntry
from retarget_framework.types import Observations
from retarget_plugins.observers.mocap.bvh import read_bvh
from retarget_plugins.observers.mocap.layouts import LAYOUTS, infer_layout
from retarget_plugins.observers.mocap.normalise import up_rotation
from retarget_plugins.observers.mocap.observer import MocapObserver, config_entries

TOLERANCE_M = 1e-9
ARM_LAYOUTS = ("smplx", "smplx55", "smplh", "mediapipe_world")


@pytest.fixture(scope="module")
def demo() -> Observations:
    return demo_observations()


def _pairwise(points: np.ndarray) -> np.ndarray:
    """(T, N, N) distances between (T, N, 3) points: equal sets are congruent."""
    return np.linalg.norm(points[:, :, None] - points[:, None], axis=-1)


def _arms(obs: Observations) -> np.ndarray:
    assert obs.truth is not None
    m = obs.truth.motion
    return np.concatenate([m.shoulders, m.elbows, m.wrists], axis=1)


def test_registered() -> None:
    entries = config_entries()
    assert all(isinstance(e, ConfigEntry) and e.group == "observer" for e in entries)
    assert [e.name for e in entries] == ["mocap", "mocap_virtual"]


@pytest.mark.parametrize("layout", [*LAYOUTS])
def test_layout_round_trip(layout: str, demo: Observations, tmp_path: Path) -> None:
    path = tmp_path / f"{layout}.npz"
    np.savez(path, joints=layout_joints(demo, layout), fps=demo.fps)
    obs = MocapObserver(path=str(path)).observe(layout)
    assert obs.fps == demo.fps and obs.frames == demo.frames
    assert any(f"layout {layout} inferred" in n for n in obs.notes)
    assert obs.init_hand_3d is not None and demo.truth is not None
    if layout == "mano2":
        assert obs.truth is None
        hands, true_hands = obs.init_hand_3d, demo.truth.motion.hands
        np.testing.assert_allclose(
            _pairwise(hands.reshape(demo.frames, -1, 3)),
            _pairwise(true_hands.reshape(demo.frames, -1, 3)),
            atol=TOLERANCE_M,
        )
        return
    np.testing.assert_allclose(_pairwise(_arms(obs)), _pairwise(_arms(demo)), atol=TOLERANCE_M)
    assert obs.truth is not None
    seen = obs.truth.motion.hand_valid
    if layout == "mediapipe_world":  # three hand points only: no hand
        assert not seen.any()
        return
    assert seen.all()
    local = obs.truth.motion.hands - obs.truth.motion.hands[:, :, :1]
    true_local = demo.truth.motion.hands - demo.truth.motion.hands[:, :, :1]
    joints = [j for j in range(21) if layout == "smplx" or j not in (4, 8, 12, 16, 20)]
    np.testing.assert_allclose(
        np.linalg.norm(local[:, :, joints], axis=-1),
        np.linalg.norm(true_local[:, :, joints], axis=-1),
        atol=TOLERANCE_M,
    )


def test_bvh_written_and_read_back(demo: Observations, tmp_path: Path) -> None:
    path = tmp_path / "take.bvh"
    write_bvh(demo, path)
    bvh = read_bvh(path)
    assert bvh.frame_time_s == pytest.approx(1.0 / demo.fps)
    wrist = bvh.positions[:, bvh.names.index("LeftHand")] / 100.0
    np.testing.assert_allclose(wrist, named_points(demo)["left_wrist"], atol=1e-8)
    obs = MocapObserver(path=str(path), units="cm").observe("take")
    assert obs.fps == pytest.approx(demo.fps)
    np.testing.assert_allclose(_pairwise(_arms(obs)), _pairwise(_arms(demo)), atol=1e-8)
    assert obs.truth is not None and obs.truth.motion.hand_valid.all()


def test_bvh_euler_order(tmp_path: Path) -> None:
    """Rotation channels compose in their listed order: Z X Y is Rz · Rx · Ry."""
    path = tmp_path / "two.bvh"
    path.write_text(
        "HIERARCHY\nROOT Root\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition "
        "Zrotation Xrotation Yrotation\n JOINT Child\n {\n  OFFSET 0 10 0\n  CHANNELS 3 "
        "Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 5 0\n  }\n }\n}\n"
        "MOTION\nFrames: 1\nFrame Time: 0.04\n1 2 3 30 40 50 10 20 30\n"
    )
    bvh = read_bvh(path)
    R_root = Rotation.from_euler("ZXY", [30, 40, 50], degrees=True).as_matrix()
    R_child = R_root @ Rotation.from_euler("ZXY", [10, 20, 30], degrees=True).as_matrix()
    child = np.array([1.0, 2.0, 3.0]) + R_root @ [0.0, 10.0, 0.0]
    np.testing.assert_allclose(bvh.positions[0, 1], child, atol=1e-12)
    np.testing.assert_allclose(bvh.positions[0, 2], child + R_child @ [0.0, 5.0, 0.0], atol=1e-12)
    assert bvh.names == ("Root", "Child", "Child_end")


def test_refuses_parameter_files(tmp_path: Path) -> None:
    path = tmp_path / "amass.npz"
    np.savez(path, poses=np.zeros((5, 156)), betas=np.zeros(16), trans=np.zeros((5, 3)))
    with pytest.raises(InputError, match=r"model-parameter file.*Export the joints first"):
        MocapObserver(path=str(path), fps=30).observe("amass")


def test_refuses_ambiguous_layouts(tmp_path: Path) -> None:
    path = tmp_path / "odd.npy"
    np.save(path, np.zeros((4, 30, 3)))
    with pytest.raises(InputError, match=r"30 joints match no known layout.*smplx"):
        MocapObserver(path=str(path), fps=30).observe("odd")
    with pytest.raises(InputError, match="no known layout"):
        infer_layout(17, "here")


def test_fps_required_for_arrays(demo: Observations, tmp_path: Path) -> None:
    path = tmp_path / "take.npy"
    np.save(path, layout_joints(demo, "smplx"))
    with pytest.raises(ConfigError, match=r"observer.fps"):
        MocapObserver(path=str(path)).observe("take")
    assert MocapObserver(path=str(path), fps=60).observe("take").fps == 60


def test_units_and_up(demo: Observations, tmp_path: Path) -> None:
    joints = layout_joints(demo, "smplx")
    mm = tmp_path / "mm.npz"
    np.savez(mm, joints=1000.0 * joints, fps=30)
    with pytest.raises(InputError, match=r"observer.units=mm would give"):
        MocapObserver(path=str(mm)).observe("mm")
    reference = MocapObserver(path=str(tmp_path / "mm.npz"), units="mm").observe("mm")
    z_up = tmp_path / "zup.npz"
    R = up_rotation("y")  # file y-up -> z-up
    np.savez(z_up, joints=joints @ R.T, fps=30)
    with pytest.raises(InputError, match=r"set observer.up=z"):
        MocapObserver(path=str(z_up)).observe("zup")
    turned = MocapObserver(path=str(z_up), up="z").observe("zup")
    assert reference.truth is not None and turned.truth is not None
    np.testing.assert_allclose(turned.truth.motion.wrists, reference.truth.motion.wrists, atol=1e-9)
    down = tmp_path / "down.npz"
    np.savez(down, joints=joints * np.array([1.0, -1.0, -1.0]), fps=30)
    flipped = MocapObserver(path=str(down), up="-y").observe("down")
    assert flipped.truth is not None
    np.testing.assert_allclose(
        flipped.truth.motion.wrists, reference.truth.motion.wrists, atol=1e-9
    )


def test_swapped_sides_refused(demo: Observations, tmp_path: Path) -> None:
    joints = layout_joints(demo, "smplx")
    mirrored = tmp_path / "mirror.npz"
    np.savez(mirrored, joints=joints * np.array([-1.0, 1.0, 1.0]), fps=30)
    with pytest.raises(InputError, match="left and right look swapped"):
        MocapObserver(path=str(mirrored)).observe("mirror")


def test_options_checked(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"observer.units"):
        MocapObserver(path="x.npz", units="inch")
    with pytest.raises(ConfigError, match=r"camera=virtual"):
        MocapObserver(path="x.npz", perception="realistic")
    with pytest.raises(InputError, match="no such file"):
        MocapObserver(path=str(tmp_path / "none.npz")).observe("none")


def _run(overrides: list[str], out: Path, observer: str = "mocap") -> dict[str, float]:
    with Retargeter(
        ["+robot=haier_s01", "+solver=batched", f"observer={observer}", *overrides]
    ) as rt:
        summary = rt.run(out)
    (metrics,) = summary["sequences"].values()
    return metrics


def test_the_preset_retargets_the_mocap_as_it_is_unless_told_otherwise() -> None:
    """observer=mocap selects the pass-through reconstruction; the command line still wins,
    and observer=mocap_virtual keeps the run's defaults (the monocular pipeline)."""
    base = ["+robot=haier_s01", "+solver=batched", "observer.path=take.npz"]

    def chosen(*overrides: str) -> tuple[str, str]:
        cfg = compose([*base, *overrides])
        return cfg.reconstruction._target_.rsplit(".", 1)[1], cfg.repair._target_.rsplit(".", 1)[1]

    assert chosen("observer=mocap") == ("Framewise", "NoRepair")
    assert chosen("observer=mocap", "reconstruction=unified") == ("Unified", "NoRepair")
    assert chosen("observer=mocap_virtual") == ("Unified", "RoundTrip")


def test_camera_none_retargets_the_mocap(demo: Observations, tmp_path: Path) -> None:
    path = tmp_path / "take.npz"
    np.savez(path, joints=layout_joints(demo, "smplh"), fps=demo.fps)
    m = _run([f"observer.path={path}", "~sinks.plots"], tmp_path / "out")
    assert m["truth.upper_arm_deg_mean"] <= 1.0 and m["truth.forearm_deg_mean"] <= 1.0


def test_camera_virtual_gives_truth_metrics(demo: Observations, tmp_path: Path) -> None:
    path = tmp_path / "take.npz"
    np.savez(path, joints=layout_joints(demo, "smplx"), fps=demo.fps)
    m = _run(
        [f"observer.path={path}", "observer.virtual.yaw_deg=20", "~sinks.plots"],
        tmp_path / "out",
        observer="mocap_virtual",
    )
    assert np.isfinite(m["truth.upper_arm_deg_mean"]) and np.isfinite(m["truth.palm_deg_mean"])
    assert m["truth.upper_arm_deg_mean"] < 15.0
