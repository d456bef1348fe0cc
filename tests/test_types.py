"""The data passed between stages (retarget_framework/types.py): each container refuses a
field of the wrong type or shape on construction, naming the field and the shape it wants,
and its derived properties follow from its fields."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from retarget_framework.errors import InputError
from retarget_framework.types import (
    N_BODY,
    N_HAND_LANDMARKS,
    N_HANDS,
    R_CAMERA_TO_ROBOT,
    GeometricTargets,
    HumanMotion,
    IKCandidates,
    IKResult,
    Observations,
    RobotTrajectory,
)

T = 5


def targets(**fields: object) -> GeometricTargets:
    base: dict[str, object] = {
        "sequence": "s",
        "fps": 30.0,
        "active": np.ones((T, N_HANDS), dtype=bool),
        "palm_rotation_robot": np.broadcast_to(np.eye(3), (T, N_HANDS, 3, 3)).copy(),
    }
    return GeometricTargets(**{**base, **fields})  # type: ignore[arg-type]


def observations(**fields: object) -> Observations:
    base: dict[str, object] = {
        "sequence": "s",
        "fps": 30.0,
        "image_size": (640, 480),
        "intrinsics": np.eye(3),
        "valid": np.ones(T, dtype=bool),
    }
    return Observations(**{**base, **fields})  # type: ignore[arg-type]


def motion(**fields: object) -> HumanMotion:
    joints = np.zeros((T, N_HANDS, 3))
    base: dict[str, object] = {
        "sequence": "s",
        "fps": 30.0,
        "shoulders": joints,
        "elbows": joints,
        "wrists": joints,
        "hands": np.zeros((T, N_HANDS, N_HAND_LANDMARKS, 3)),
        "valid": np.ones(T, dtype=bool),
        "hand_valid": np.ones((T, N_HANDS), dtype=bool),
    }
    return HumanMotion(**{**base, **fields})  # type: ignore[arg-type]


def test_a_field_of_the_wrong_shape_is_named_with_the_shape_it_wants() -> None:
    with pytest.raises(InputError, match=r"GeometricTargets\[s\]\.wrist_relation has shape "):
        targets(wrist_relation=np.zeros((T, 3)))
    with pytest.raises(InputError, match=r"has shape \(4, 2, 3\), expected \(5, 2, 3\)"):
        targets(upper_arm_dir_robot=np.zeros((T - 1, N_HANDS, 3)))
    with pytest.raises(InputError, match=r"IKResult\.residual has shape \(4,\), expected \(5\)"):
        IKResult(q_arms=np.zeros((T, 14)), residual=np.zeros(T - 1), converged=np.ones(T, bool))
    with pytest.raises(
        InputError, match=r"RobotTrajectory\[s\]\.q has shape \(5, 3\), expected \(\*, 2\)"
    ):
        RobotTrajectory("s", np.zeros((T, 3)), ("a", "b"), 30.0, np.zeros(T), np.zeros(T))


def test_a_list_where_an_array_belongs_is_refused() -> None:
    with pytest.raises(
        InputError, match=r"Observations\[s\]\.valid must be a numpy array, got list"
    ):
        observations(valid=[True] * T)


def test_optional_fields_may_be_absent_but_not_misshapen() -> None:
    assert targets().upper_arm_dir_robot is None
    with pytest.raises(InputError, match="body_2d has shape"):
        observations(body_2d=np.zeros((T, N_BODY, 3)))


def test_observations_check_their_rate_image_and_confidences() -> None:
    with pytest.raises(InputError, match=r"fps must be a positive number, got 0\.0"):
        observations(fps=0.0)
    with pytest.raises(
        InputError, match=r"image_size must be positive \(width, height\), got 0x480"
    ):
        observations(image_size=(0, 480))
    with pytest.raises(InputError, match="body_2d_conf must hold finite confidences in"):
        observations(body_2d_conf=np.full((T, N_BODY), 1.5))
    with pytest.raises(InputError, match=r"init_params\['shape'\] has \(4,\) frames, expected 5"):
        observations(init_params={"shape": np.zeros((T - 1, 3))})


def test_a_frame_slice_cuts_every_per_frame_field_and_drops_the_truth() -> None:
    conf = np.linspace(0.0, 1.0, T * N_BODY).reshape(T, N_BODY)
    obs = observations(body_2d_conf=conf, init_params={"pose": np.arange(T * 2.0).reshape(T, 2)})
    cut = obs.frames_slice(1, 4)
    assert cut.frames == 3
    np.testing.assert_array_equal(cut.body_2d_conf, conf[1:4])
    np.testing.assert_array_equal(cut.init_params["pose"], obs.init_params["pose"][1:4])
    assert cut.body_2d is None and cut.truth is None


def test_human_motion_refuses_unbridged_gaps() -> None:
    wrists = np.zeros((T, N_HANDS, 3))
    wrists[2, 0, 1] = np.nan
    with pytest.raises(InputError, match=r"HumanMotion\[s\]\.wrists contains NaN or inf"):
        motion(wrists=wrists)
    assert motion().frames == T


def test_targets_frame_must_be_torso_or_camera() -> None:
    with pytest.raises(InputError, match="frame must be 'torso' or 'camera', got 'world'"):
        targets(frame="world")


def test_targets_are_bilateral_where_both_arms_are_active_in_some_frame() -> None:
    one_arm = np.zeros((T, N_HANDS), dtype=bool)
    one_arm[:, 0] = True
    assert targets().bilateral
    assert not targets(active=one_arm).bilateral
    alternating = one_arm.copy()
    alternating[3] = True
    assert targets(active=alternating).bilateral


def test_the_camera_axes_default_to_the_papers_fixed_rotation() -> None:
    default = targets().camera_to_robot_rotations()
    assert default.shape == (T, 3, 3)
    np.testing.assert_array_equal(default, np.broadcast_to(R_CAMERA_TO_ROBOT, (T, 3, 3)))
    own = np.broadcast_to(np.eye(3), (T, 3, 3)).copy()
    assert targets(camera_to_robot=own).camera_to_robot_rotations() is own


def test_ik_candidates_must_cover_the_results_frames() -> None:
    K, A = 3, 14
    candidates = IKCandidates(
        q_arms=np.zeros((T + 1, K, A)),
        residual=np.zeros((T + 1, K)),
        converged=np.ones((T + 1, K), dtype=bool),
        stage_residuals=np.zeros((T + 1, K, 4)),
    )
    ok = dataclasses.replace(
        candidates,
        q_arms=candidates.q_arms[:T],
        residual=candidates.residual[:T],
        converged=candidates.converged[:T],
        stage_residuals=candidates.stage_residuals[:T],
    )
    result = {"q_arms": np.zeros((T, A)), "residual": np.zeros(T), "converged": np.ones(T, bool)}
    assert IKResult(**result, candidates=ok).candidates is ok
    with pytest.raises(InputError, match=r"IKResult\.candidates hold 6 frames, the result 5"):
        IKResult(**result, candidates=candidates)
    with pytest.raises(InputError, match=r"IKCandidates\.stage_residuals has shape"):
        dataclasses.replace(ok, stage_residuals=np.zeros((T, K, 3)))
