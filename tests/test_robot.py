"""RobotKinematics validation of descriptions, and command/configuration maps."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from retarget_framework.errors import RobotDescriptionError
from retarget_framework.robot import RobotKinematics


def _description():
    from retarget_framework.robot_yaml import UrdfRobot
    from retarget_plugins.robots.haier_s01 import ROBOT_FILE

    return UrdfRobot(str(ROBOT_FILE)).description()


def test_missing_frame_is_named_with_alternatives() -> None:
    d = _description()
    arm = dataclasses.replace(d.arms[0], palm_frame="left_plam")
    with pytest.raises(RobotDescriptionError, match=r"left_plam.*frames there"):
        RobotKinematics(dataclasses.replace(d, arms=(arm, d.arms[1])))


def test_missing_joint_is_named() -> None:
    d = _description()
    arm = dataclasses.replace(d.arms[1], joints=(*d.arms[1].joints[:-1], "right_wrist_rol"))
    with pytest.raises(RobotDescriptionError, match="right_wrist_rol"):
        RobotKinematics(dataclasses.replace(d, arms=(d.arms[0], arm)))


def test_preset_outside_limits_is_named() -> None:
    d = _description()
    presets = dict(d.hands[0].presets)
    presets["fist"] = (0.0, 0.0, 9.0, 0.0, 0.0, 0.0)
    hand = dataclasses.replace(d.hands[0], presets=presets)
    with pytest.raises(RobotDescriptionError, match=r"preset 'fist'.*left_index_joint"):
        RobotKinematics(dataclasses.replace(d, hands=(hand, d.hands[1])))


def test_reference_outside_limits_and_unknown_joint() -> None:
    d = _description()
    with pytest.raises(RobotDescriptionError, match="reference configuration"):
        RobotKinematics(dataclasses.replace(d, reference={**d.reference, "left_elbow_joint": -1.0}))
    with pytest.raises(RobotDescriptionError, match="not an arm joint"):
        RobotKinematics(dataclasses.replace(d, reference={"left_knee": 0.0}))


def test_missing_urdf() -> None:
    d = _description()
    with pytest.raises(RobotDescriptionError, match="URDF not found"):
        RobotKinematics(dataclasses.replace(d, urdf_path=d.urdf_path.with_name("nope.urdf")))


def test_unknown_preset_lists_valid_states(haier) -> None:
    with pytest.raises(RobotDescriptionError, match=r"valid: .*'fist'"):
        haier.description.hands[0].preset("victory")


def test_commands_map_to_configuration_with_mimics(haier, rng: np.random.Generator) -> None:
    cmd = rng.uniform(haier.lower, haier.upper)
    q = haier.configuration(cmd)
    np.testing.assert_array_equal(q[haier.command_q_index], cmd)
    assert haier.mimic_q_index, "the S01 hands couple their distal joints"
    for qi, qd, mimic in haier.mimic_q_index:
        assert np.isclose(q[qi], mimic.multiplier * q[qd] + mimic.offset)


def test_layout_slices(haier) -> None:
    assert haier.n_commands == 26
    assert haier.arm_slice(1) == slice(7, 14)
    assert haier.hand_slice(0) == slice(14, 20) and haier.hand_slice(1) == slice(20, 26)
    assert haier.command_names[haier.hand_slice(1)][0] == "right_thumb_rotation_joint"


def test_substitutes_and_description_notes_reach_the_notes() -> None:
    """A hand state formed by another preset is stated in every run's report (the engine
    writes ``RobotKinematics.notes`` into it), never replaced silently."""
    from retarget_framework.robot_yaml import UrdfRobot
    from retarget_plugins.robots.haier_s01 import ROBOT_FILE

    kin = UrdfRobot(str(ROBOT_FILE), substitutes={"four": "open"}).kinematics
    for hand in kin.description.hands:
        assert hand.preset("four") == hand.preset("open")
    assert kin.notes == (
        "robot 'haier_s01': the left hand cannot form 'four'; it forms 'open' instead",
        "robot 'haier_s01': the right hand cannot form 'four'; it forms 'open' instead",
    )
    d = dataclasses.replace(UrdfRobot(str(ROBOT_FILE)).description(), notes=("torso fixed",))
    assert RobotKinematics(d).notes == ("torso fixed",)
