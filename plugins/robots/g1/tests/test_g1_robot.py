"""The G1 plugin: derived frames, limits, mirrored presets, registration, full check."""

from __future__ import annotations

import numpy as np
import pytest
import retarget_g1
from retarget_g1 import derive

from retarget_framework.geometry import arm_geometry
from retarget_framework.plugins import options, registered_entries
from retarget_framework.robot_check import check_robot
from retarget_framework.types import LEFT, RIGHT, SIDES

PLANE_TOL = 1e-9  # shoulder, elbow, wrist in the plane normal to the elbow axis [unit]
FLEXION_TOL_RAD = 1e-4
URDF_DIGITS_TOL = 1e-10  # the derived URDF writes 12 significant digits
N_RANDOM = 20


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261214)


def test_registered_through_its_own_distribution():
    assert "g1" in options("robot")
    (entry,) = [r for r in registered_entries() if r.entry.name == "g1"]
    assert entry.distribution == "retarget-g1"
    assert entry.entry.node is retarget_g1.G1Config


def test_config_instantiates_through_hydra():
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    cfg = OmegaConf.structured(retarget_g1.G1Config)
    cfg.reference.left_elbow_joint = 1.0
    robot = instantiate(cfg, _convert_="all")
    assert isinstance(robot, retarget_g1.G1)
    kin = robot.kinematics
    assert kin.reference_commands[list(kin.command_names).index("left_elbow_joint")] == 1.0


def test_command_layout(g1):
    assert g1.n_commands == 28 and g1.arm_dof == 14
    assert g1.command_names[:7] == retarget_g1.arm_joint_names("left")
    assert g1.command_names[14:21] == retarget_g1.hand_channel_names("left")
    assert g1.command_names[21:] == retarget_g1.hand_channel_names("right")
    assert g1.mimics == ()  # channels are the hand's joints


def test_legs_and_waist_are_locked_at_the_standing_reference(g1, rng):
    model = g1.model
    for commands in rng.uniform(g1.lower, g1.upper, size=(5, g1.n_commands)):
        q = g1.configuration(commands)
        for name, value in retarget_g1.locked_joints().items():
            assert q[model.idx_qs[model.getJointId(name)]] == value
    assert len(g1.description.locked) == 15  # 2 × 6 leg joints + 3 waist joints


def test_segment_points_lie_in_the_elbow_hinge_plane(g1, rng):
    """The placo solver (and a hinge elbow's constant bend axis) need shoulder, elbow and
    wrist centres in the plane normal to the elbow axis, on every configuration."""
    import pinocchio as pin

    model, data = g1.model, g1.data
    for q_arms in rng.uniform(g1.arm_lower, g1.arm_upper, size=(N_RANDOM, g1.arm_dof)):
        q = g1.configuration_from_arms(q_arms)
        f = g1.features(q)
        pin.computeJointJacobians(model, data, q)
        for s, side in enumerate(SIDES):
            jid = model.getJointId(f"{side}_elbow_joint")
            J = pin.getJointJacobian(model, data, jid, pin.ReferenceFrame.WORLD)
            hinge = J[3:, model.idx_vs[jid]]
            assert abs(hinge @ (f.elbow[s] - f.shoulder[s])) < PLANE_TOL
            assert abs(hinge @ (f.wrist[s] - f.elbow[s])) < PLANE_TOL


def test_elbow_stops_at_straight_and_the_reference_is_relaxed(g1):
    straight = derive.elbow_straight_angles(derive.source_urdf())
    for side in SIDES:
        i = g1.command_names.index(f"{side}_elbow_joint")
        assert g1.upper[i] == pytest.approx(straight[side], abs=URDF_DIGITS_TOL)
        assert pytest.approx(straight[side], abs=FLEXION_TOL_RAD) == retarget_g1.ELBOW_STRAIGHT_RAD
    ref = g1.reference_features
    geo = arm_geometry(ref.shoulder[None], ref.elbow[None], ref.wrist[None])
    np.testing.assert_allclose(geo.flexion_rad[0], retarget_g1.RELAXED_FLEXION_RAD, atol=1e-3)
    # at straight the flexion is zero
    q = g1.reference_commands.copy()
    q[g1.command_names.index("left_elbow_joint")] = straight["left"]
    f = g1.features(g1.configuration(q))
    assert arm_geometry(f.shoulder[None], f.elbow[None], f.wrist[None]).flexion_rad[0, LEFT] < 1e-6


def _finger_points(g1, commands: np.ndarray, side: str) -> np.ndarray:
    """Finger link origins (7, 3) in that hand's palm link frame [m]."""
    import pinocchio as pin

    q = g1.configuration(commands)
    pin.framesForwardKinematics(g1.model, g1.data, q)
    palm = g1.data.oMf[g1.model.getFrameId(f"{side}_hand_palm_link")]
    points = []
    for channel in retarget_g1.HAND_CHANNELS:
        link = f"{side}_{channel}_link"
        points.append(palm.actInv(g1.data.oMf[g1.model.getFrameId(link)].translation))
    return np.array(points)


@pytest.mark.parametrize("state", sorted(retarget_g1.default_closing()))
def test_presets_are_mirror_images_on_the_two_hands(g1, state):
    """Same shape on both hands: the right hand's finger points are the left's mirrored
    through the palm link's x-z plane (checks CLOSING_SIGN against the URDF axes)."""
    cmd = g1.reference_commands.copy()
    for s in range(2):
        cmd[g1.hand_slice(s)] = g1.description.hands[s].preset(state)
    left, right = _finger_points(g1, cmd, "left"), _finger_points(g1, cmd, "right")
    np.testing.assert_allclose(right, left * np.array([1.0, -1.0, 1.0]), atol=1e-9)


def test_fist_closes_toward_the_palm_side_that_the_palm_frame_names(g1):
    """Fingers close toward the palm: the right palm frame's z (= x × y) points out of the
    palm, the left's out of the back — the human palm frame's convention."""
    import pinocchio as pin

    def tips(state: str) -> np.ndarray:
        cmd = g1.reference_commands.copy()
        for s in range(2):
            cmd[g1.hand_slice(s)] = g1.description.hands[s].preset(state)
        pin.framesForwardKinematics(g1.model, g1.data, g1.configuration(cmd))
        return np.array(
            [
                g1.data.oMf[g1.model.getFrameId(f"{side}_hand_index_1_link")].translation
                for side in SIDES
            ]
        )

    closing = tips("fist") - tips("open")
    palms = g1.reference_features.palm_rotation
    assert palms[RIGHT][:, 2] @ closing[RIGHT] > 0.0
    assert palms[LEFT][:, 2] @ closing[LEFT] < 0.0


def test_hand_cannot_form_three_and_four_and_says_so(g1):
    for hand in g1.description.hands:
        assert hand.preset("three") == hand.preset("open")
        assert hand.preset("four") == hand.preset("two")
    notes = " ".join(g1.notes)
    assert "cannot form 'four'; it forms 'two'" in notes
    assert "cannot form 'three'; it forms 'open'" in notes


def test_derived_urdf_is_cached_per_source_and_version(tmp_path, monkeypatch):
    monkeypatch.setenv(derive.CACHE_ENV, str(tmp_path))
    first = derive.derived_urdf()
    assert first.is_relative_to(tmp_path)
    stamp = first.stat().st_mtime_ns
    assert derive.derived_urdf() == first and first.stat().st_mtime_ns == stamp
    text = first.read_text()
    assert "package://" not in text and 'fusestatic="false"' in text
    for side in SIDES:
        for role in ("shoulder", "elbow", "wrist", "palm"):
            assert f'<link name="{derive.frame_name(side, role)}"' in text


def test_an_unwritable_home_gives_a_temporary_cache(tmp_path, monkeypatch):
    """With HOME not writable (here under a file) and no cache variable, the derived URDF
    goes to a temporary directory with one warning (it raised three chained tracebacks)."""
    import tempfile

    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.delenv(derive.CACHE_ENV, raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(blocker / "home"))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    path = derive.derived_urdf()
    assert path.is_relative_to(tmp_path / "tmp") and path.is_file()


@pytest.mark.slow
def test_g1_passes_every_check():
    report = check_robot(retarget_g1.G1(), fk_samples=8, round_trip_frames=8)
    assert report.ok, report.text()
    assert {f"round trip {s}" for s in options("solver")} <= {r.name for r in report.results}
