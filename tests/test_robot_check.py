"""``retarget-plugins check``: good robots pass; broken copies fail naming the problem."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import pinocchio as pin
import pytest

from retarget_framework.errors import PluginError
from retarget_framework.plugins import complete_options, hookimpl, options, plugin_manager
from retarget_framework.robot import Robot, RobotDescription
from retarget_framework.robot_check import (
    CheckReport,
    KinematicsLibrary,
    check_robot,
    load_robot,
    round_trip_targets,
)

FAST = {"fk_samples": 4, "round_trip_frames": 4}
ROUND_TRIP_SEED = 20261215


class _Broken(Robot):
    """An out-of-tree-style plugin: the Haier S01's description with one edit applied."""

    def __init__(self, edit) -> None:
        self.edit = edit

    def description(self) -> RobotDescription:
        from retarget_framework.robot_yaml import UrdfRobot
        from retarget_plugins.robots.haier_s01 import ROBOT_FILE

        return self.edit(UrdfRobot(str(ROBOT_FILE)).description())


def missing_palm_frame(d: RobotDescription) -> RobotDescription:
    arm = dataclasses.replace(d.arms[0], palm_frame="left_plam")
    return dataclasses.replace(d, arms=(arm, d.arms[1]))


def preset_outside_limits(d: RobotDescription) -> RobotDescription:
    presets = dict(d.hands[1].presets)
    presets["fist"] = (0.5, 0.8, 9.0, 1.5, 1.5, 1.5)
    hand = dataclasses.replace(d.hands[1], presets=presets)
    return dataclasses.replace(d, hands=(d.hands[0], hand))


def wrist_frame_after_the_wrist(d: RobotDescription) -> RobotDescription:
    arms = tuple(dataclasses.replace(a, wrist_frame=a.palm_frame) for a in d.arms)
    return dataclasses.replace(d, arms=arms)


def failed(report: CheckReport) -> dict[str, str]:
    return {r.name: r.detail for r in report.problems()}


def test_haier_passes_every_check() -> None:
    report = check_robot(load_robot("haier_s01"), **FAST)
    assert report.ok, report.text()
    names = [r.name for r in report.results]
    for check in ("libraries", "frames", "limits", "presets", "reference", "arm structure"):
        assert check in names
    assert {f"round trip {s}" for s in options("solver")} <= set(names)
    for errors in report.round_trip_errors_deg.values():
        assert max(errors.values()) < 1.0


def test_missing_frame_is_named() -> None:
    report = check_robot(_Broken(missing_palm_frame), solvers=(), **FAST)
    problems = failed(report)
    assert "left palm frame 'left_plam'" in problems["frames"]
    assert "kinematics" in problems  # RobotKinematics refuses it too, naming the frame
    assert "left_plam" in problems["kinematics"]


def test_preset_outside_limits_is_named() -> None:
    report = check_robot(_Broken(preset_outside_limits), solvers=(), **FAST)
    detail = failed(report)["presets"]
    assert "right preset 'fist'" in detail and "right_index_joint=9.0000" in detail


def test_wrist_frame_on_the_hand_is_rejected() -> None:
    report = check_robot(_Broken(wrist_frame_after_the_wrist), solvers=(), **FAST)
    assert "before the wrist joints" in failed(report)["arm structure"]


def test_unknown_robot_lists_the_installed_ones() -> None:
    with pytest.raises(PluginError, match=r"no robot 'nao'.*'haier_s01'"):
        load_robot("nao")


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    code = "from retarget_framework.cli import plugins_main; plugins_main()"
    return subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=600
    )


@pytest.mark.slow
@pytest.mark.parametrize("robot", complete_options("robot"))
def test_cli_check_passes_on_every_installed_robot(robot: str) -> None:
    run = _cli("check", robot, "--frames", "8", "--fk-samples", "5")
    assert run.returncode == 0, run.stdout + run.stderr
    assert "all checks passed" in run.stdout
    assert "FAIL" not in run.stdout


def test_cli_check_of_an_unknown_robot_exits_2() -> None:
    run = _cli("check", "nao")
    assert run.returncode == 2
    assert "haier_s01" in run.stderr


class _ShiftedLibrary(KinematicsLibrary):
    """A plugin's library that places every frame 1 mm off and reads one limit wrong."""

    name = "Shifted"

    def __init__(self, urdf: str) -> None:
        self.pinocchio = pin.buildModelFromUrdf(urdf)
        self.data = self.pinocchio.createData()

    def poses(self, joint_values, frames):  # type: ignore[no-untyped-def]
        model, q = self.pinocchio, pin.neutral(self.pinocchio)
        for name, value in joint_values.items():
            q[model.idx_qs[model.getJointId(name)]] = value
        pin.framesForwardKinematics(model, self.data, q)
        out = {}
        for f in frames:
            T = self.data.oMf[model.getFrameId(f)].homogeneous.copy()
            T[0, 3] += 1e-3
            out[f] = T
        return out

    def limits(self, joints):  # type: ignore[no-untyped-def]
        return {joints[0]: (-9.0, 9.0)}


class _Unloadable(KinematicsLibrary):
    name = "Unloadable"

    def __init__(self, urdf: str) -> None:
        raise RuntimeError("no such robot format")

    def poses(self, joint_values, frames):  # type: ignore[no-untyped-def]
        raise AssertionError("never loaded")


class _LibraryPlugin:
    """A third party's plugin adding its kinematics library to the check."""

    def __init__(self, library: type[KinematicsLibrary]) -> None:
        self.library = library

    @hookimpl
    def retarget_framework_check_robot(self, description):  # type: ignore[no-untyped-def]
        return self.library


@pytest.mark.parametrize("library", [_ShiftedLibrary, _Unloadable])
def test_a_plugins_library_is_compared_with_pinocchio(library) -> None:  # type: ignore[no-untyped-def]
    plugin = _LibraryPlugin(library)
    plugin_manager().register(plugin)
    try:
        report = check_robot(load_robot("haier_s01"), solvers=(), **FAST)
    finally:
        plugin_manager().unregister(plugin)
    problems = failed(report)
    if library is _Unloadable:
        assert problems["libraries"].startswith("Unloadable cannot load haier_s01.urdf: no such")
        assert "frames" not in problems and "limits" not in problems
    else:
        assert "Shifted disagrees with Pinocchio" in problems["frames"]
        assert "by 1.00e-03 m" in problems["frames"]
        assert "Shifted reads 'left_shoulder_pitch_joint' limits (-9.0, 9.0)" in problems["limits"]
        assert "libraries" not in problems
    names = [r.name for r in report.results]
    assert "libraries" in names  # the built-in libraries are still loaded and compared


@pytest.mark.parametrize("robot", complete_options("robot"))
def test_round_trip_targets_are_exact_at_the_samples(robot: str) -> None:
    """The objective vanishes at the sampled configurations (so a solver's round trip
    measures the solver, not inconsistent targets) — including the bilateral relation."""
    from retarget_framework.objective import FrameObjective
    from retarget_framework.objective_terms import ALL_TERMS, ObjectiveWeights, frame_targets

    kin = load_robot(robot).kinematics
    q_true, targets = round_trip_targets(kin, 8, ROUND_TRIP_SEED)
    objective = FrameObjective(kin, ObjectiveWeights())
    for t in range(8):
        assert objective.cost(q_true[t], frame_targets(targets, t), ALL_TERMS) < 1e-20
