"""The Haier S01 plugin: one URDF, three libraries that agree, limits, frames, config."""

from __future__ import annotations

import numpy as np
import pytest

from retarget_framework.robot import RobotKinematics
from retarget_framework.robot_yaml import UrdfRobot
from retarget_framework.types import SIDES
from retarget_plugins.robots.haier_s01 import ROBOT_FILE, URDF_PATH
from retarget_plugins.robots.haier_s01 import generate_urdf as gen

FK_POSITION_TOL_M = 1e-6  # cross-library frame position agreement [m]
FK_ROTATION_TOL_RAD = 1e-6  # cross-library frame rotation agreement [rad]
LENGTH_TOL_M = 1e-9  # segment lengths measured by FK [m]
ORTHONORMAL_TOL = 1e-9
N_RANDOM_CONFIGURATIONS = 50
NAMED_FRAMES = tuple(
    f"{side}_{role}" for side in SIDES for role in ("shoulder", "elbow", "wrist", "palm")
)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240601)


@pytest.fixture(scope="module")
def kinematics() -> RobotKinematics:
    return UrdfRobot(str(ROBOT_FILE)).kinematics


def random_commands(kin: RobotKinematics, rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, C) commands drawn uniformly within the command limits [rad]."""
    return rng.uniform(kin.lower, kin.upper, size=(n, kin.n_commands))


def rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Geodesic distance between two rotations [rad]."""
    cos = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


def pinocchio_frames(kin: RobotKinematics, q: np.ndarray) -> dict[str, np.ndarray]:
    import pinocchio as pin

    pin.framesForwardKinematics(kin.model, kin.data, q)
    return {n: kin.data.oMf[kin.model.getFrameId(n)].homogeneous.copy() for n in NAMED_FRAMES}


def joint_values(kin: RobotKinematics, q: np.ndarray) -> dict[str, float]:
    """Every 1-DoF joint's value in a Pinocchio configuration (mimics included) [rad]."""
    model = kin.model
    return {model.names[j]: float(q[model.idx_qs[j]]) for j in range(1, model.njoints)}


# -- (a) Pinocchio, Placo and MuJoCo agree -------------------------------------------------
def test_three_libraries_agree_on_named_frames(kinematics, rng):
    import mujoco
    import placo

    placo_robot = placo.RobotWrapper(str(URDF_PATH))
    mj_model = mujoco.MjModel.from_xml_path(str(URDF_PATH))
    mj_data = mujoco.MjData(mj_model)
    assert mj_model.neq == len(kinematics.mimics), "MuJoCo turns each <mimic> into an equality"

    for commands in random_commands(kinematics, rng, N_RANDOM_CONFIGURATIONS):
        q = kinematics.configuration(commands)
        expected = pinocchio_frames(kinematics, q)
        values = joint_values(kinematics, q)

        for name, value in values.items():
            placo_robot.set_joint(name, value)
        placo_robot.update_kinematics()

        for name, value in values.items():  # mimic joints too: mj_kinematics ignores equalities
            mj_data.qpos[mj_model.joint(name).qposadr[0]] = value
        mujoco.mj_kinematics(mj_model, mj_data)

        for frame, T in expected.items():
            T_placo = np.asarray(placo_robot.get_T_world_frame(frame))
            body = mj_data.body(frame)
            R_mj = np.asarray(body.xmat).reshape(3, 3)
            for lib, p, R in (
                ("placo", T_placo[:3, 3], T_placo[:3, :3]),
                ("mujoco", np.asarray(body.xpos), R_mj),
            ):
                assert np.linalg.norm(p - T[:3, 3]) <= FK_POSITION_TOL_M, (lib, frame)
                assert rotation_angle(R, T[:3, :3]) <= FK_ROTATION_TOL_RAD, (lib, frame)


# -- (b) coupling respects every limit ------------------------------------------------------
def test_mimic_coupling_respects_limits_over_driver_range(kinematics):
    model = kinematics.model
    lower, upper = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
    assert len(kinematics.mimics) == 10  # a distal joint per finger, per hand
    for mimic in kinematics.mimics:
        driver = model.getJointId(mimic.driver)
        follower = model.getJointId(mimic.joint)
        qd, qf = model.idx_qs[driver], model.idx_qs[follower]
        sweep = np.linspace(lower[qd], upper[qd], 201)
        coupled = mimic.multiplier * sweep + mimic.offset
        assert np.all(coupled >= lower[qf]) and np.all(coupled <= upper[qf]), mimic


def test_presets_and_reference_within_limits(kinematics):
    lo, hi = (
        np.asarray(kinematics.model.lowerPositionLimit),
        np.asarray(kinematics.model.upperPositionLimit),
    )
    for side, hand in enumerate(kinematics.description.hands):
        assert set(hand.presets) >= {
            "open",
            "fist",
            "one",
            "two",
            "three",
            "four",
            "thumb",
            "grasp",
        }
        for state in hand.presets:
            cmd = kinematics.reference_commands.copy()
            cmd[kinematics.hand_slice(side)] = hand.preset(state)
            q = kinematics.configuration(cmd)
            assert np.all(q >= lo) and np.all(q <= hi), (SIDES[side], state)
    q_ref = kinematics.q_reference
    assert np.all(q_ref >= lo) and np.all(q_ref <= hi)


# -- (c) the framework's view of the robot ---------------------------------------------------
def test_command_layout(kinematics):
    expected = (
        [f"left_{j}_joint" for j in gen.ARM_JOINTS]
        + [f"right_{j}_joint" for j in gen.ARM_JOINTS]
        + [f"left_{c}_joint" for c in gen.HAND_CHANNELS]
        + [f"right_{c}_joint" for c in gen.HAND_CHANNELS]
    )
    assert kinematics.n_commands == 26
    assert list(kinematics.command_names) == expected
    assert kinematics.arm_dof == 14


def test_proportions_measured_by_forward_kinematics(kinematics, rng):
    assert kinematics.shoulder_width == pytest.approx(0.40, abs=LENGTH_TOL_M)
    for commands in random_commands(kinematics, rng, 10):
        f = kinematics.features(kinematics.configuration(commands))
        upper = np.linalg.norm(f.elbow - f.shoulder, axis=1)
        fore = np.linalg.norm(f.wrist - f.elbow, axis=1)
        np.testing.assert_allclose(upper, 0.28, atol=LENGTH_TOL_M)
        np.testing.assert_allclose(fore, 0.26, atol=LENGTH_TOL_M)
        np.testing.assert_allclose(f.shoulder[:, 2], f.shoulder[0, 2], atol=LENGTH_TOL_M)


def test_reference_pose_palms_point_down_and_frames_are_right_handed(kinematics, rng):
    ref = kinematics.reference_features
    for side in range(2):
        palm_x = ref.palm_rotation[side][:, 0]
        assert palm_x[2] < -0.95, (SIDES[side], palm_x)
        assert ref.wrist[side, 2] < ref.elbow[side, 2] < ref.shoulder[side, 2]
    # Arms relaxed at the sides: each wrist stays on its own side, outside the torso.
    assert ref.wrist[0, 1] > 0.16 and ref.wrist[1, 1] < -0.16
    configurations = [kinematics.q_reference] + [
        kinematics.configuration(c) for c in random_commands(kinematics, rng, 10)
    ]
    for q in configurations:
        for R in kinematics.features(q).palm_rotation:
            np.testing.assert_allclose(R.T @ R, np.eye(3), atol=ORTHONORMAL_TOL)
            assert np.linalg.det(R) == pytest.approx(1.0, abs=ORTHONORMAL_TOL)


def test_palm_frame_follows_the_human_convention(kinematics):
    """Arms raised forward with the palms down: x forward, y = index->little points to the
    right for the right hand and to the left for the left hand."""
    cmd = kinematics.reference_commands.copy()
    names = list(kinematics.command_names)
    for side in SIDES:
        cmd[names.index(f"{side}_shoulder_pitch_joint")] = -np.pi / 2
        cmd[names.index(f"{side}_shoulder_roll_joint")] = 0.0
        cmd[names.index(f"{side}_elbow_joint")] = 0.0
    # Hanging, the palm faces medially; raising the arm forward keeps it medial, so pronate
    # by a quarter turn (mirrored) to face it down.
    cmd[names.index("left_wrist_yaw_joint")] = -np.pi / 2
    cmd[names.index("right_wrist_yaw_joint")] = np.pi / 2
    R_left, R_right = kinematics.features(kinematics.configuration(cmd)).palm_rotation
    np.testing.assert_allclose(R_left[:, 0], [1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(R_right[:, 0], [1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(R_right[:, 1], [0, -1, 0], atol=1e-9)
    np.testing.assert_allclose(R_left[:, 1], [0, 1, 0], atol=1e-9)


def test_shoulder_and_wrist_axes_intersect(kinematics, rng):
    """Each arm's three shoulder (and three wrist) axes pass through the shoulder (wrist)
    frame: rotating about any of them leaves that point still."""
    import pinocchio as pin

    model, data = kinematics.model, kinematics.data
    for commands in random_commands(kinematics, rng, 5):
        q = kinematics.configuration(commands)
        features = kinematics.features(q)
        pin.computeJointJacobians(model, data, q)
        for s, side in enumerate(SIDES):
            for group, centre in (("shoulder", features.shoulder), ("wrist", features.wrist)):
                for axis in ("pitch", "roll", "yaw"):
                    jid = model.getJointId(f"{side}_{group}_{axis}_joint")
                    column = pin.getJointJacobian(model, data, jid, pin.ReferenceFrame.WORLD)[
                        :, model.idx_vs[jid]
                    ]
                    v_origin, omega = column[:3], column[3:]
                    point_velocity = v_origin + np.cross(omega, centre[s])
                    assert np.linalg.norm(point_velocity) < 1e-9, (side, group, axis)


# -- (d) the committed URDF is the generator's output ----------------------------------------
def test_committed_urdf_matches_generator():
    assert URDF_PATH.read_text() == gen.urdf_text(), (
        "haier_s01.urdf is stale: run python plugins/robots/haier_s01/generate_urdf.py"
    )


# -- (e) the registered description file -> Hydra instantiate -------------------------------
def test_config_entry_instantiates_through_hydra():
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    from retarget_framework.plugins import registered_entries

    (reg,) = [
        r for r in registered_entries() if (r.entry.group, r.entry.name) == ("robot", "haier_s01")
    ]
    assert reg.plugin == "haier_s01" and reg.distribution == "retarget-framework"
    cfg = OmegaConf.structured(reg.entry.node)
    assert cfg.description == str(ROBOT_FILE)
    cfg.reference.left_elbow_joint = 0.3
    robot = instantiate(cfg)
    assert isinstance(robot, UrdfRobot)
    desc = robot.description()
    assert desc.reference["left_elbow_joint"] == pytest.approx(0.3)
    assert desc.reference["right_elbow_joint"] == pytest.approx(0.15)  # the file's
    assert desc.hands[1].preset("fist") == (0.5, 0.8, 1.5, 1.5, 1.5, 1.5)
    assert desc.arms[0].collision_links == (
        "left_upper_arm_link",
        "left_forearm_link",
        "left_hand_link",
    )
    kin = robot.kinematics
    assert kin.reference_commands[list(kin.command_names).index("left_elbow_joint")] == 0.3


def test_the_description_file_names_the_generators_joints_and_frames():
    """haier_s01.yaml and generate_urdf.py's tables agree: the arm joints, collision links
    and hand channels the file names are the generator's, and its URDF is the generated one."""
    desc = UrdfRobot(str(ROBOT_FILE)).description()
    assert desc.urdf_path == URDF_PATH
    for side, arm, hand in zip(SIDES, desc.arms, desc.hands, strict=True):
        assert arm.joints == gen.arm_joint_names(side)
        assert arm.collision_links == gen.collision_links(side)
        assert hand.channels == gen.hand_channel_names(side)
        assert (arm.shoulder_frame, arm.palm_frame) == (f"{side}_shoulder", f"{side}_palm")


def test_config_composes_from_the_yaml_preset():
    from hydra import compose, initialize_config_module
    from hydra.utils import instantiate

    from retarget_framework.plugins import register_configs

    register_configs()
    with initialize_config_module(config_module="retarget_conf", version_base=None):
        cfg = compose(config_name="robot/haier_s01")
    robot = instantiate(cfg.robot)
    assert isinstance(robot, UrdfRobot)
    assert robot.kinematics.n_commands == 26
