"""Hand-made bad inputs at every boundary: options, observer files, observations, robots.

Each case asserts that the project's own error type is raised and that its message names
what is at fault (the option's path, the file, the field or joint) and, where there are
any, the valid alternatives. The option checks are the ones ``retarget`` runs before
Hydra (:func:`check_arguments`, :func:`check_overrides`), called in-process so the 40-odd
cases stay fast; ``tests/test_cli.py`` covers the same checks through a subprocess.
"""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from retarget_framework.errors import (
    ConfigError,
    InputError,
    RetargetError,
    RobotDescriptionError,
)

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
SAM3D = DATA / "sam3d_body"
BASE = ["+robot=haier_s01", "+solver=batched"]


@pytest.fixture(scope="module", autouse=True)
def _configs() -> None:
    from retarget_framework.plugins import register_configs

    register_configs()


def _arguments(*argv: str) -> Callable[[], object]:
    from retarget_framework.arguments import check_arguments

    return lambda: check_arguments(list(argv))


def _overrides(*argv: str) -> Callable[[], object]:
    from retarget_framework.arguments import check_overrides

    return lambda: check_overrides([*BASE, *argv])


# (case id, error type, build the failing call (tmp_path -> callable), required fragments)
OPTION_CASES: list[tuple[str, type[RetargetError], Callable[..., object], list[str]]] = [
    (
        "robot and solver missing",
        ConfigError,
        lambda _: _arguments(),
        ["+robot=<name>", "+solver=<name>", "'haier_s01'", "'batched'", "'placo'"],
    ),
    (
        "unknown robot",
        ConfigError,
        lambda _: _arguments("+robot=haier_s02", "+solver=batched"),
        ["unknown robot 'haier_s02'", "'haier_s01'"],
    ),
    (
        "unknown solver",
        ConfigError,
        lambda _: _arguments("+robot=haier_s01", "+solver=ikfast"),
        ["unknown solver 'ikfast'", "'batched'", "'pinocchio'", "'placo'"],
    ),
    (
        "unknown observer",
        ConfigError,
        lambda _: _arguments(*BASE, "observer=webcam"),
        ["unknown observer 'webcam'", "'video'", "'sam3d_body'", "'pose_file'"],
    ),
    (
        "unknown hand adapter",
        ConfigError,
        lambda _: _arguments(*BASE, "hands=glove"),
        ["unknown hands 'glove'; installed hands:", "'handshape'", "'none'"],
    ),
    (
        "unknown reconstruction",
        ConfigError,
        lambda _: _arguments(*BASE, "reconstruction=magic"),
        ["unknown reconstruction 'magic'", "'unified'", "'framewise'"],
    ),
    (
        "misspelt solver option",
        ConfigError,
        lambda _: _overrides("solver.max_iteration=3"),
        ["solver.max_iteration", "valid options of solver:", "'max_iterations'"],
    ),
    (
        "misspelt observer option",
        ConfigError,
        lambda _: _overrides("observer.sequense=person"),
        ["observer.sequense", "valid options of observer:", "'sequence'"],
    ),
    (
        "wrong type of a float option",
        ConfigError,
        lambda _: _overrides("observer.fps=fast"),
        ["observer.fps", "'fast'", "Float", "valid options of observer:"],
    ),
    (
        "wrong type of a bool option",
        ConfigError,
        lambda _: _overrides("output.video=maybe"),
        ["output.video", "'maybe'", "bool", "valid options of output:", "'rerun'"],
    ),
    (
        "an option of another choice of the group",
        ConfigError,
        lambda _: _overrides("resample.fps=1e6"),
        [
            "resample.fps",
            "the selected resample takes no options",
            "resample.fps is an option of resample=resample",
        ],
    ),
    (
        "misspelt top-level group",
        ConfigError,
        lambda _: _overrides("outptu.dir=/tmp/x"),
        ["outptu", "valid options of the run:", "'output'"],
    ),
    (
        "misspelt nested option",
        ConfigError,
        lambda _: _overrides("solver.weights.palmm=1"),
        ["solver.weights.palmm", "valid options of solver.weights:", "'palm'"],
    ),
    (
        "misspelt clearance option",
        ConfigError,
        lambda _: _overrides("clearance.margin=0.1"),
        ["clearance.margin", "'margin_m'"],
    ),
    (
        "misspelt filter option",
        ConfigError,
        lambda _: _overrides("filter.sigma=2"),
        ["filter.sigma", "'sigma_frames'"],
    ),
]


def _demo(**options: object) -> Callable[[], object]:
    from retarget_plugins.observers.demo import DemoObserver

    return lambda: DemoObserver(**options)  # type: ignore[arg-type]


def _solver(**options: object) -> Callable[[], object]:
    from retarget_plugins.solvers.batched import BatchedSolver

    return lambda: BatchedSolver(**options)


def _fifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


def _video(path: Path | str, **options: object) -> Callable[[], object]:
    from retarget_plugins.observers.video.observer import VideoObserver

    return lambda: VideoObserver(path=str(path), cache=False, **options)  # type: ignore[arg-type]


def _sam3d(path: Path, **options: object) -> Callable[[], object]:
    from retarget_plugins.observers.sam3d_body.observer import Sam3dBodyObserver

    return lambda: Sam3dBodyObserver(str(path), focal_px=2535.0, **options)  # type: ignore[arg-type]


def _text_file(tmp: Path, name: str, text: str = "not what you think\n") -> Path:
    path = tmp / name
    path.write_text(text)
    return path


def _dir_with(tmp: Path, name: str, **arrays: object) -> Path:
    root = tmp / "frames"
    root.mkdir()
    np.savez(root / name, **arrays)  # type: ignore[arg-type]
    return root


PLUGIN_CASES: list[tuple[str, type[RetargetError], Callable[..., object], list[str]]] = [
    (
        "unknown demo sequence",
        ConfigError,
        lambda _: _demo(sequence="persn"),
        ["observer.sequence='persn'", "'person'", "'thank_you'", "'all'"],
    ),
    ("demo frame rate zero", ConfigError, lambda _: _demo(fps=0), ["observer.fps", "positive"]),
    (
        "solver with no candidate",
        ConfigError,
        lambda _: _solver(candidates=0),
        ["solver.candidates must be >= 1", "got 0"],
    ),
    (
        "solver with more candidates than starts in its library",
        ConfigError,
        lambda _: _solver(candidates=100_000),
        ["solver.candidates=100000 exceeds solver.library_size=2048", "valid: candidates"],
    ),
    (
        "solver option that does not exist",
        ConfigError,
        lambda _: _solver(candidatez=2),
        ["'candidatez'"],
    ),
    (
        "video file that does not exist",
        InputError,
        lambda tmp: _video(tmp / "clip.mp4"),
        ["observer.path=", "clip.mp4", "no such file"],
    ),
    (
        "video path that is a directory",
        InputError,
        lambda tmp: _video(tmp),
        ["observer.path=", "is a directory; expected a video file"],
    ),
    (
        "video path that is a device (it would never end)",
        InputError,
        lambda _: _video("/dev/zero"),
        ["observer.path='/dev/zero'", "is a character device, not a regular file"],
    ),
    (
        "video path that is a FIFO (it would block)",
        InputError,
        lambda tmp: _video(_fifo(tmp / "clip.mp4")),
        ["is a FIFO, not a regular file; expected a video file"],
    ),
    (
        "pose path that is a device",
        InputError,
        lambda _: _pose(Path("/dev/zero")),
        ["is a character device, not a regular file; expected a .pose file"],
    ),
    (
        "video option out of range",
        ConfigError,
        lambda tmp: _video(tmp / "clip.mp4", max_frames=0),
        ["observer.max_frames must be >= 1"],
    ),
    (
        "video model complexity not offered",
        ConfigError,
        lambda tmp: _video(tmp / "clip.mp4", body_model_complexity=3),
        ["observer.body_model_complexity", "0, 1 or 2"],
    ),
    (
        "a text file given as the video",
        InputError,
        lambda tmp: _video(_text_file(tmp, "notes.mp4")),
        ["notes.mp4", "OpenCV cannot open", ".mp4"],
    ),
    (
        "sam3d_body path is a file",
        InputError,
        lambda _: _sam3d(SAM3D / "img_subj00.npz"),
        ["observer.path=", "img_subj00.npz", "is not a directory"],
    ),
    (
        "sam3d_body directory without outputs",
        InputError,
        lambda tmp: _sam3d(tmp),
        ["no SAM 3D Body outputs found", "one .npz per frame", "_data.npz"],
    ),
    (
        "sam3d_body given the hand3d joints file",
        InputError,
        lambda tmp: _sam3d(_dir_with(tmp, "0000.npz", **_hand3d())),
        ["0000.npz", "missing key(s)", "'pred_keypoints_3d'", "required:"],
    ),
    (
        "sam3d_body object array without allow_pickle",
        InputError,
        lambda tmp: _sam3d(_dir_with(tmp, "0000.npz", data=np.array([{"a": 1}], dtype=object))),
        ["0000.npz", "'data'", "object array", "observer.allow_pickle=true"],
    ),
    (
        "sam3d_body frame rate negative",
        ConfigError,
        lambda _: _sam3d(SAM3D, fps=-30.0),
        ["observer.fps must be a positive number", "-30"],
    ),
    (
        "pose_file given a text file",
        InputError,
        lambda tmp: _pose(_text_file(tmp, "clip.pose")),
        ["clip.pose", "not a readable pose-format .pose file"],
    ),
    (
        "pose_file person that is not in the file",
        InputError,
        lambda _: _pose(DATA / "pose" / "sign_hand_estimation_a.pose", person=3),
        ["sign_hand_estimation_a.pose", "observer.person=3", "holds 1 people"],
    ),
    (
        "sam_body4d validity file of an unknown format",
        InputError,
        lambda tmp: _validity(_text_file(tmp, "valid.txt", "1 1 0\n")),
        ["observer.validity=", "valid.txt", "valid suffixes", "'.json'", "'.npz'"],
    ),
    (
        "sam_body4d validity of the wrong length",
        InputError,
        lambda tmp: _validity(_text_file(tmp, "valid.json", "[1, 1, 1]")),
        ["valid.json", "has 3 flags, but the sequence has 4 frames"],
    ),
]


def _hand3d() -> dict[str, np.ndarray]:
    with np.load(DATA / "hand3d" / "hand_open_close_right_joints.npz", allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


def _pose(path: Path, **options: object) -> Callable[[], object]:
    pytest.importorskip("pose_format")
    from retarget_plugins.observers.pose_file.observer import PoseFileObserver

    return lambda: PoseFileObserver(path=str(path), **options)  # type: ignore[arg-type]


def _validity(path: Path) -> Callable[[], object]:
    from retarget_plugins.observers.sam_body4d import read_validity

    return lambda: read_validity(path, 4, None)


def _observations(**changes: object) -> Callable[[], object]:
    from retarget_framework.types import Observations

    T = 4
    fields: dict[str, object] = {
        "sequence": "clip",
        "fps": 30.0,
        "image_size": (640, 480),
        "intrinsics": np.eye(3),
        "valid": np.ones(T, dtype=bool),
        "body_2d": np.zeros((T, 10, 2)),
        "body_2d_conf": np.ones((T, 10)),
        "hand_2d": np.zeros((T, 2, 21, 2)),
        "hand_2d_conf": np.ones((T, 2, 21)),
    }
    fields.update(changes)
    return lambda: Observations(**fields)  # type: ignore[arg-type]


OBSERVATION_CASES: list[tuple[str, type[RetargetError], Callable[..., object], list[str]]] = [
    (
        "confidence above one",
        InputError,
        lambda _: _observations(body_2d_conf=np.full((4, 10), 1.5)),
        ["Observations[clip].body_2d_conf", "[0, 1]"],
    ),
    (
        "NaN confidence",
        InputError,
        lambda _: _observations(hand_2d_conf=np.full((4, 2, 21), np.nan)),
        ["Observations[clip].hand_2d_conf", "finite"],
    ),
    (
        "hand landmarks of the wrong shape",
        InputError,
        lambda _: _observations(hand_2d=np.zeros((4, 2, 20, 2))),
        ["Observations[clip].hand_2d", "(4, 2, 20, 2)", "expected (4, 2, 21, 2)"],
    ),
    (
        "frame count disagrees between fields",
        InputError,
        lambda _: _observations(body_2d=np.zeros((5, 10, 2))),
        ["Observations[clip].body_2d", "expected (4, 10, 2)"],
    ),
    (
        "negative frame rate",
        InputError,
        lambda _: _observations(fps=-1.0),
        ["Observations[clip].fps", "positive"],
    ),
    (
        "empty image",
        InputError,
        lambda _: _observations(image_size=(0, 480)),
        ["Observations[clip].image_size", "0x480"],
    ),
]


def _robot(tmp: Path, change: str) -> Callable[[], object]:
    from retarget_framework.robot import RobotKinematics
    from retarget_framework.robot_yaml import UrdfRobot
    from retarget_plugins.robots.haier_s01 import ROBOT_FILE

    d = UrdfRobot(str(ROBOT_FILE)).description()
    if change == "frame":
        arm = dataclasses.replace(d.arms[0], palm_frame="left_plam")
        d = dataclasses.replace(d, arms=(arm, d.arms[1]))
    elif change == "joint":
        arm = dataclasses.replace(d.arms[1], joints=(*d.arms[1].joints[:-1], "right_wrist_rol"))
        d = dataclasses.replace(d, arms=(d.arms[0], arm))
    elif change == "preset":
        presets = {**d.hands[0].presets, "fist": (0.0, 0.0, 9.0, 0.0, 0.0, 0.0)}
        d = dataclasses.replace(
            d, hands=(dataclasses.replace(d.hands[0], presets=presets), d.hands[1])
        )
    elif change == "reference":
        d = dataclasses.replace(d, reference={**d.reference, "left_elbow_joint": -1.0})
    elif change == "limits":
        # The elbow's limits swapped in a copy of the URDF (a typo in a hand-edited file).
        urdf = d.urdf_path.read_text()
        joint = re.search(r'<joint name="left_elbow_joint".*?</joint>', urdf, re.S)
        assert joint is not None
        block = joint.group(0)
        limit = re.search(r'lower="([^"]+)" upper="([^"]+)"', block)
        assert limit is not None
        swapped = block.replace(
            limit.group(0), f'lower="{limit.group(2)}" upper="{limit.group(1)}"'
        )
        (tmp / "robot.urdf").write_text(urdf.replace(block, swapped))
        d = dataclasses.replace(d, urdf_path=tmp / "robot.urdf")
    elif change == "urdf":
        d = dataclasses.replace(d, urdf_path=tmp / "missing.urdf")
    return lambda: RobotKinematics(d)


def _preset(name: str) -> Callable[[], object]:
    from retarget_framework.robot_yaml import UrdfRobot
    from retarget_plugins.robots.haier_s01 import ROBOT_FILE

    return lambda: UrdfRobot(str(ROBOT_FILE)).description().hands[0].preset(name)


ROBOT_CASES: list[tuple[str, type[RetargetError], Callable[..., object], list[str]]] = [
    (
        "palm frame missing",
        RobotDescriptionError,
        lambda tmp: _robot(tmp, "frame"),
        ["left_plam", "frames there"],
    ),
    (
        "arm joint missing",
        RobotDescriptionError,
        lambda tmp: _robot(tmp, "joint"),
        ["right_wrist_rol"],
    ),
    (
        "hand preset outside its limits",
        RobotDescriptionError,
        lambda tmp: _robot(tmp, "preset"),
        ["preset 'fist'", "left_index_joint"],
    ),
    (
        "reference pose outside the limits",
        RobotDescriptionError,
        lambda tmp: _robot(tmp, "reference"),
        ["reference configuration", "left_elbow_joint"],
    ),
    (
        "joint limits with lower > upper",
        RobotDescriptionError,
        lambda tmp: _robot(tmp, "limits"),
        ["lower > upper", "left_elbow_joint"],
    ),
    (
        "URDF file missing",
        RobotDescriptionError,
        lambda tmp: _robot(tmp, "urdf"),
        ["URDF not found", "missing.urdf"],
    ),
    (
        "unknown handshape preset",
        RobotDescriptionError,
        lambda _: _preset("victory"),
        ["'victory'", "valid:", "'fist'", "'open'"],
    ),
]

CASES = [*OPTION_CASES, *PLUGIN_CASES, *OBSERVATION_CASES, *ROBOT_CASES]


def test_there_are_at_least_25_distinct_cases() -> None:
    assert len({c[0] for c in CASES}) == len(CASES) >= 25


@pytest.mark.parametrize(
    ("error", "build", "fragments"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_bad_input_is_named_with_the_valid_alternatives(
    error: type[RetargetError],
    build: Callable[[Path], Callable[[], object]],
    fragments: list[str],
    tmp_path: Path,
) -> None:
    call = build(tmp_path)
    with pytest.raises(error) as info:
        call()
    message = str(info.value)
    missing = [f for f in fragments if f not in message]
    assert not missing, f"message {message!r} lacks {missing}"
