"""The ``batched`` solver and batched kinematics: agreement with Pinocchio and with the
per-frame ``pinocchio`` solver, and results independent of the chunking.

The contract every solver keeps (round trip, limits, determinism, workers, options) is
``test_solver_contract.py``."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from objective_cases import random_targets, well_conditioned
from solver_cases import (
    ROUND_TRIP_SEED,
    round_trip_targets,
)

from retarget_framework.batch_kinematics import frame_index
from retarget_framework.batch_objective import BatchObjective, RowTargets
from retarget_framework.geometry import angle_between_deg, arm_geometry, rotation_angle_deg
from retarget_framework.objective import FrameObjective
from retarget_framework.objective_terms import ALL_TERMS, ObjectiveWeights
from retarget_framework.types import FRAME_ROLES, N_HANDS, GeometricTargets
from retarget_plugins.solvers import retarget_framework_register
from retarget_plugins.solvers.batched import BatchedSolver, BatchedSolverConfig
from retarget_plugins.solvers.pinocchio_solver import PinocchioSolver

FK_TOLERANCE = 1e-9  # batched vs Pinocchio placements and Jacobians
FD_STEP_RAD = 1e-6
FD_TOLERANCE = 1e-6
AGREEMENT_DEG = 0.5  # batched vs pinocchio, per frame, directions and palm [deg]
AGREEMENT_FRAMES = 40
DEMO_SEQUENCES = ("i", "grasp_right_mid")


def _frame_targets_as_sequence(ft_list) -> GeometricTargets:
    """Stack FrameTargets into a GeometricTargets (for the batched objective)."""

    def stack(name):
        return np.stack([getattr(ft, name) for ft in ft_list])

    return GeometricTargets(
        sequence="random",
        fps=30.0,
        active=stack("active"),
        palm_rotation_robot=stack("palm_rotation"),
        palm_weight=stack("palm_weight"),
        upper_arm_dir_robot=stack("upper_arm"),
        forearm_dir_robot=stack("forearm"),
        elbow_flexion_rad=stack("flexion"),
        elbow_bend_dir_robot=stack("bend_dir"),
        elbow_bend_weight=stack("bend_weight"),
        elbow_position_robot=stack("elbow_position"),
        wrist_position_robot=stack("wrist_position"),
        wrist_relation=stack("relation"),
        bilateral_weight=np.array([ft.bilateral_weight for ft in ft_list]),
    )


def _assert_matches_pinocchio(robot, q) -> None:
    """Batched placements and world-aligned Jacobians at q (N, A) equal Pinocchio's."""
    poses = robot.batch.poses(q, jacobians=True)
    assert poses.jacobian is not None
    model, data = robot.model, robot.model.createData()
    for n in range(q.shape[0]):
        pin.computeJointJacobians(model, data, robot.configuration_from_arms(q[n]))
        pin.updateFramePlacements(model, data)
        for role in FRAME_ROLES:
            for side in range(N_HANDS):
                fid, k = robot.frame_ids[role][side], frame_index(role, side)
                np.testing.assert_allclose(
                    poses.position[n, k], data.oMf[fid].translation, atol=FK_TOLERANCE
                )
                np.testing.assert_allclose(
                    poses.rotation[n, k], data.oMf[fid].rotation, atol=FK_TOLERANCE
                )
                J = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
                np.testing.assert_allclose(
                    poses.jacobian[n, k], J[:, robot.arm_v_index], atol=FK_TOLERANCE
                )


def test_batched_fk_and_jacobians_match_pinocchio(installed_robot, rng):
    robot = installed_robot
    q = rng.uniform(robot.arm_lower, robot.arm_upper, size=(30, robot.arm_dof))
    _assert_matches_pinocchio(robot, q)


def test_batched_fk_handles_prismatic_and_unaligned_joints(haier, rng, tmp_path):
    """A robot whose left elbow is prismatic and whose right shoulder yaw turns about an
    unaligned axis: the compiled chain still matches Pinocchio (read from the model, not
    the joint type names)."""
    import dataclasses

    from retarget_framework.robot import RobotKinematics

    urdf = haier.description.urdf_path.read_text()
    urdf = urdf.replace(
        '<joint name="left_elbow_joint" type="revolute">',
        '<joint name="left_elbow_joint" type="prismatic">',
    )
    start = urdf.index('<joint name="right_shoulder_yaw_joint"')
    axis = urdf.index("<axis ", start)
    urdf = urdf[:axis] + '<axis xyz="0.3 -0.5 0.81" />' + urdf[urdf.index("/>", axis) + 2 :]
    path = tmp_path / "modified.urdf"
    path.write_text(urdf)
    robot = RobotKinematics(dataclasses.replace(haier.description, urdf_path=path))

    def joint_type(name: str) -> str:
        return robot.model.joints[robot.model.getJointId(name)].shortname()

    assert joint_type("left_elbow_joint").startswith("JointModelP")
    assert "Unaligned" in joint_type("right_shoulder_yaw_joint")
    q = rng.uniform(robot.arm_lower, robot.arm_upper, size=(12, robot.arm_dof))
    _assert_matches_pinocchio(robot, q)


def test_batched_jacobians_match_finite_differences(haier, rng):
    q = rng.uniform(haier.arm_lower, haier.arm_upper, size=(10, haier.arm_dof))
    J = haier.batch.poses(q, jacobians=True).jacobian
    assert J is not None
    for a in range(haier.arm_dof):
        step = np.zeros(haier.arm_dof)
        step[a] = FD_STEP_RAD
        plus, minus = haier.batch.poses(q + step), haier.batch.poses(q - step)
        dp = (plus.position - minus.position) / (2 * FD_STEP_RAD)
        np.testing.assert_allclose(J[:, :, :3, a], dp, atol=FD_TOLERANCE)
        # Angular velocity in world axes: vee(dR Rᵀ).
        dR = (plus.rotation - minus.rotation) / (2 * FD_STEP_RAD)
        W = dR @ np.swapaxes(haier.batch.poses(q).rotation, -1, -2)
        w = np.stack([W[..., 2, 1], W[..., 0, 2], W[..., 1, 0]], axis=-1)
        np.testing.assert_allclose(J[:, :, 3:, a], w, atol=FD_TOLERANCE)


def test_features_batch_matches_per_configuration_features(haier, rng):
    q = rng.uniform(haier.arm_lower, haier.arm_upper, size=(12, haier.arm_dof))
    batch = haier.features_batch(q)
    for n in range(q.shape[0]):
        one = haier.features(haier.configuration_from_arms(q[n]))
        for field in one._fields:
            np.testing.assert_allclose(getattr(batch, field)[n], getattr(one, field), atol=1e-12)


def test_batched_objective_matches_frame_objective(haier, rng):
    """Rows of a whole sequence's targets (RowTargets.from_targets) give the cost,
    gradient and Gauss-Newton matrix of each frame's own (FrameObjective), term by term."""
    weights = ObjectiveWeights()
    frame = FrameObjective(haier, weights)
    batch = BatchObjective(haier, weights)
    qs, fts = [], []
    while len(qs) < 20:
        q, ft = rng.uniform(haier.arm_lower, haier.arm_upper), random_targets(rng)
        if well_conditioned(haier, q, ft):
            qs.append(q)
            fts.append(ft)
    rt = RowTargets.from_targets(_frame_targets_as_sequence(fts), weights)
    free = np.ones(haier.arm_dof, dtype=bool)
    for term in ALL_TERMS:
        r, J = batch.evaluate(np.array(qs), rt, (term,))
        assert J is not None
        for n, (q, ft) in enumerate(zip(qs, fts, strict=True)):
            rf, Jf = frame.evaluate(q, ft, (term,), free, q, regularize=False)
            assert Jf is not None
            np.testing.assert_allclose(r[n] @ r[n], rf @ rf, rtol=1e-12, atol=1e-14, err_msg=term)
            np.testing.assert_allclose(J[n].T @ r[n], Jf.T @ rf, atol=1e-10, err_msg=term)
            np.testing.assert_allclose(J[n].T @ J[n], Jf.T @ Jf, atol=1e-10, err_msg=term)


def test_rows_of_chosen_frames_equal_the_same_rows_of_the_whole_sequence(rng):
    """RowTargets.from_targets(..., frames) (the continuity refine's rows) is exactly
    .take(frames) of the whole sequence's rows, repeats and order included."""
    fts = [random_targets(rng) for _ in range(9)]
    targets = _frame_targets_as_sequence(fts)
    weights = ObjectiveWeights()
    frames = np.array([7, 2, 2, 0])
    some = RowTargets.from_targets(targets, weights, frames)
    every = RowTargets.from_targets(targets, weights).take(frames)
    for name, a, b in zip(RowTargets._fields, some, every, strict=True):
        np.testing.assert_array_equal(a, b, err_msg=name)


def test_frame_objective_stage_cost_is_the_compiled_evaluate(haier, rng):
    """FrameObjective.stage_cost and cost (summed in the kernel, regularization in closed
    form) equal rᵀr of evaluate (the stacked rows) for every term, free mask and anchor,
    one-armed targets, and targets with NaN: NaN on an active arm's term gives NaN, on an
    inactive arm nothing."""
    frame = FrameObjective(haier, ObjectiveWeights())
    A = haier.arm_dof
    checked = 0
    for _ in range(12):
        q, ft = rng.uniform(haier.arm_lower, haier.arm_upper), random_targets(rng)
        one_arm = ft._replace(active=np.array([False, True]))
        broken = ft._replace(upper_arm=np.where([[True], [False]], np.nan, ft.upper_arm))
        no_palm_weight = ft._replace(palm_weight=np.array([np.nan, 1.0]))
        for targets in (
            ft,
            one_arm,
            broken,
            one_arm._replace(upper_arm=broken.upper_arm),
            no_palm_weight,
            one_arm._replace(palm_weight=no_palm_weight.palm_weight),
        ):
            free = rng.uniform(size=A) < 0.7
            anchor = rng.uniform(haier.arm_lower, haier.arm_upper)
            for terms in [*((t,) for t in ALL_TERMS), ALL_TERMS]:
                r, _ = frame.evaluate(q, targets, terms, free, anchor, jacobians=False)
                got = frame.stage_cost(q, targets, terms, free, anchor)
                np.testing.assert_allclose(got, r @ r, rtol=1e-10, atol=1e-14, err_msg=terms)
                checked += 1
            r, _ = frame.evaluate(q, targets, ALL_TERMS, free, q, jacobians=False, regularize=False)
            np.testing.assert_allclose(frame.cost(q, targets), r @ r, rtol=1e-10, atol=1e-14)
    assert checked == 12 * 6 * (len(ALL_TERMS) + 1)
    # cost has no regularization: a non-finite joint of the inactive arm stays out of it.
    q_nan = np.where(frame.side_mask[0], np.nan, q)
    r, _ = frame.evaluate(q_nan, one_arm, ALL_TERMS, free, q, jacobians=False, regularize=False)
    assert np.isfinite(r @ r)
    np.testing.assert_allclose(frame.cost(q_nan, one_arm), r @ r, rtol=1e-10)
    assert np.isnan(frame.cost(q, broken))
    assert np.isfinite(frame.cost(q, broken._replace(active=np.array([False, True]))))


def _direction_and_palm_gap_deg(robot, a, b) -> dict[str, np.ndarray]:
    fa, fb = robot.features_batch(a), robot.features_batch(b)
    ga = arm_geometry(fa.shoulder, fa.elbow, fa.wrist)
    gb = arm_geometry(fb.shoulder, fb.elbow, fb.wrist)
    return {
        "upper_arm": angle_between_deg(ga.upper_arm, gb.upper_arm),
        "forearm": angle_between_deg(ga.forearm, gb.forearm),
        "palm": rotation_angle_deg(fa.palm_rotation, fb.palm_rotation),
    }


def _assert_agree(robot, targets: GeometricTargets) -> None:
    batched = BatchedSolver(workers=1).solve(targets, robot)
    frame = PinocchioSolver(workers=1).solve(targets, robot)
    active = targets.active
    for name, gap in _direction_and_palm_gap_deg(robot, batched.q_arms, frame.q_arms).items():
        worst = float(np.nanmax(np.where(active, gap, 0.0)))
        assert worst <= AGREEMENT_DEG, f"{targets.sequence}: {name} differs by {worst:.3f} deg"
    np.testing.assert_allclose(batched.residual, frame.residual, atol=1e-6)
    assert np.array_equal(batched.converged, frame.converged)


def test_agrees_with_pinocchio_on_round_trip_configurations(haier):
    case = round_trip_targets(haier, AGREEMENT_FRAMES, ROUND_TRIP_SEED + 7)
    _assert_agree(haier, case.targets)


@pytest.fixture(scope="module")
def demo_targets(haier):
    from retarget_plugins.observers.demo import DemoObserver
    from retarget_plugins.reconstruction.framewise import Framewise
    from retarget_plugins.targets.geometry import RelativeGeometry

    observer, extractor = DemoObserver(), RelativeGeometry()
    return {
        name: extractor.extract(Framewise().reconstruct(observer.observe(name)), haier)
        for name in DEMO_SEQUENCES
    }


@pytest.mark.parametrize("sequence", DEMO_SEQUENCES)
def test_agrees_with_pinocchio_on_demo_sequences(haier, demo_targets, sequence):
    _assert_agree(haier, demo_targets[sequence])


def test_the_chunking_does_not_change_the_result(haier, monkeypatch):
    import retarget_plugins.solvers.batched as batched

    targets = round_trip_targets(haier, 24, ROUND_TRIP_SEED + 2).targets
    first = BatchedSolver().solve(targets, haier)
    monkeypatch.setattr(batched, "CHUNK_FRAMES", 5)
    chunked = BatchedSolver().solve(targets, haier)
    assert np.array_equal(first.q_arms, chunked.q_arms)
    assert np.array_equal(first.residual, chunked.residual)


def test_config_is_registered():
    entries = {e.name: e for e in retarget_framework_register()}
    assert entries["batched"].node is BatchedSolverConfig
    assert BatchedSolverConfig()._target_ == "retarget_plugins.solvers.batched.BatchedSolver"
