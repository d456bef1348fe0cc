"""Robots as data: a YAML description beside a URDF (retarget_framework.robot_yaml)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from retarget_framework.errors import RobotDescriptionError
from retarget_framework.robot_yaml import UrdfRobot, description_from_file

FIXTURE = Path(__file__).parent / "fixtures" / "yaml_robot_dist" / "retarget_yaml_robot"
ROBOT_FILE = FIXTURE / "yaml_s01.yaml"


@pytest.fixture(scope="module")
def python_s01():
    from retarget_framework.robot_check import load_robot

    return load_robot("haier_s01")


def test_the_yaml_s01_is_the_python_s01(python_s01) -> None:
    """The fixture's file describes the Haier S01: the same arms, hands, presets and
    kinematics (reference commands, limits) as the Python plugin."""
    got, want = description_from_file(ROBOT_FILE), python_s01.description()
    assert got.name == "yaml_s01" and got.urdf_path == ROBOT_FILE.with_suffix(".urdf")
    assert got.arms == want.arms and got.hands == want.hands
    assert got.package_dirs == (FIXTURE,)
    kin, ref = UrdfRobot(str(ROBOT_FILE)).kinematics, python_s01.kinematics
    assert kin.command_names == ref.command_names
    np.testing.assert_array_equal(kin.reference_commands, ref.reference_commands)
    np.testing.assert_array_equal(kin.lower, ref.lower)
    np.testing.assert_array_equal(kin.velocity_limit, ref.velocity_limit)


def test_config_fields_override_the_file(tmp_path: Path) -> None:
    robot = UrdfRobot(
        str(ROBOT_FILE),
        reference={"left_elbow_joint": 0.4},
        presets={"fist": [0.5, 0.8, 1.4, 1.4, 1.4, 1.4]},
        velocity_limits={"left_elbow_joint": 1.5},
        name="lab_s01",
    )
    d = robot.description()
    assert d.name == "lab_s01"
    assert d.reference["left_elbow_joint"] == 0.4 and d.reference["right_elbow_joint"] == 0.15
    assert d.hands[1].preset("fist")[2] == 1.4 and d.hands[1].preset("open") == (0.0,) * 6
    kin = robot.kinematics
    assert kin.velocity_limit[list(kin.command_names).index("left_elbow_joint")] == 1.5


def _broken_copy(tmp_path: Path, edit: str, old: str) -> Path:
    shutil.copy(FIXTURE / "yaml_s01.urdf", tmp_path / "yaml_s01.urdf")
    text = ROBOT_FILE.read_text()
    assert old in text
    path = tmp_path / "broken.yaml"
    path.write_text(text.replace(old, edit))
    return path


@pytest.mark.parametrize(
    ("old", "edit", "message"),
    [
        ("urdf: yaml_s01.urdf", "urdf: yaml_s01.urdf\nwrists: 2", "unknown keys ['wrists']"),
        ("  right:\n    joints", "  middle:\n    joints", "needs exactly the sides"),
        ("    palm_frame: left_palm\n", "", "arms.left needs ['palm_frame']"),
        ("presets:", "presets_by_hand:", "unknown keys ['presets_by_hand']"),
        ("left_elbow_joint: 0.15", "left_elbow_joint: bent", "reference.left_elbow_joint must"),
        ("urdf: yaml_s01.urdf", "urdf: missing.urdf", "missing.urdf"),
    ],
)
def test_a_bad_file_is_refused_naming_it_and_the_key(
    tmp_path: Path, old: str, edit: str, message: str
) -> None:
    path = _broken_copy(tmp_path, edit, old)
    with pytest.raises(RobotDescriptionError, match=r"broken\.yaml|missing\.urdf") as info:
        UrdfRobot(str(path)).kinematics  # noqa: B018  (building it is the test)
    assert message in str(info.value)


def test_a_missing_or_invalid_file_is_refused(tmp_path: Path) -> None:
    with pytest.raises(RobotDescriptionError, match="no such file"):
        UrdfRobot(str(tmp_path / "none.yaml"))
    bad = tmp_path / "bad.yaml"
    bad.write_text("arms: [unclosed\n")
    with pytest.raises(RobotDescriptionError, match=r"bad\.yaml is not valid YAML"):
        UrdfRobot(str(bad))


def test_unknown_velocity_limit_joint_is_refused(tmp_path: Path) -> None:
    robot = UrdfRobot(str(ROBOT_FILE), velocity_limits={"left_knee": 2.0})
    with pytest.raises(RobotDescriptionError, match=r"velocity_limits.*\['left_knee'\]"):
        robot.kinematics  # noqa: B018


def test_the_urdf_option_is_registered() -> None:
    from retarget_framework.plugins import options

    assert "urdf" in options("robot")


def test_a_robot_file_passes_the_check_and_the_template_says_what_it_needs() -> None:
    from retarget_framework.errors import PluginError
    from retarget_framework.robot_check import check_robot, load_robot

    report = check_robot(load_robot(str(ROBOT_FILE)), solvers=(), fk_samples=4)
    assert report.ok, report.text()
    assert report.robot == "yaml_s01"
    with pytest.raises(PluginError, match=r"robot 'urdf' needs robot\.description=<value>"):
        load_robot("urdf")
