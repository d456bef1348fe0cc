"""Retargeting metrics of the paper's section VI, measured on a finished trajectory.

``retarget.*`` (the run's self-report): the robot against the reconstructed human motion,
with the paper's definitions, in the frame of the run's targets (``targets.frame``) and
with the palm calibration the extractor recorded -- which it records even when it does
not apply it, so the ablation baselines are measured against the same reference as the
full method.

``truth.*`` and ``truth.camera.*`` (wherever the observer knows the truth): the robot
against the TRUE human geometry, in the true torso frame and in camera axes. A run's
self-report cannot see an error its own reconstruction shares (a wrong torso frame, a
bad calibration frame); these can, and neither choice of frame can hide its cost.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from retarget_framework.calibration import (
    AUTO,
    ArmDirections,
    calibrate,
    calibration_samples,
    reference_arm,
)
from retarget_framework.frames import (
    apply,
    apply_rotations,
    camera_torso_frames,
    human_bilateral_relation,
    person_to_robot,
    person_torso_frames,
    robot_torso_frame,
)
from retarget_framework.geometry import (
    ArmGeometry,
    angle_between_deg,
    arm_geometry,
    bilateral_relation,
    palm_frames,
    raised_arms,
    rotation_angle_deg,
)
from retarget_framework.robot import ArmFeatures, RobotKinematics
from retarget_framework.rotations import rotation_median
from retarget_framework.types import FloatArray, GeometricTargets, GroundTruth, HumanMotion

HEIGHT_ORDER_MIN = 0.05  # |r_y| below this (shoulder widths) has no meaningful order
BILATERAL_RAISED_DEG = 30.0  # both forearms this far from hanging: relation evaluable
BEND_OBSERVABLE = 0.5  # bending direction is scored where its observability ≥ this
# The direction metrics, (key stem, RetargetErrors field); each gets a _mean and a _p95.
DIRECTION_METRICS: tuple[tuple[str, str], ...] = (
    ("upper_arm_deg", "upper_arm_deg"),
    ("forearm_deg", "forearm_deg"),
    ("elbow_bend_dir_deg", "bend_deg"),
    ("elbow_flexion_deg", "flexion_deg"),
    ("palm_deg", "palm_deg"),
)
# Scored against the truth: the four the design names (flexion is frame-free).
TRUTH_METRICS: tuple[tuple[str, str], ...] = tuple(
    m for m in DIRECTION_METRICS if m[0] != "elbow_flexion_deg"
)


class RetargetErrors(NamedTuple):
    """Per-frame errors (T, H) in degrees (NaN where not scored) and bilateral series."""

    upper_arm_deg: FloatArray
    forearm_deg: FloatArray
    bend_deg: FloatArray
    flexion_deg: FloatArray
    palm_deg: FloatArray
    relation_human: FloatArray  # (T, 2)
    relation_robot: FloatArray  # (T, 2)
    both_raised: np.ndarray  # (T,) both human forearms raised: bilateral relations evaluable


class DirectionErrors(NamedTuple):
    """Per-frame errors (T, H) [deg], NaN where not scored."""

    upper_arm_deg: FloatArray
    forearm_deg: FloatArray
    bend_deg: FloatArray
    flexion_deg: FloatArray
    palm_deg: FloatArray


def _masked(err: FloatArray, mask: np.ndarray) -> FloatArray:
    return np.where(mask, err, np.nan)


def _geometry_errors(
    human: ArmGeometry,
    achieved: ArmGeometry,
    palm_target: FloatArray,
    palm_achieved: FloatArray,
    scored: np.ndarray,
    palm_scored: np.ndarray,
) -> DirectionErrors:
    """(T, H) upper-arm, forearm, bend, flexion and palm errors [deg], NaN where unscored."""
    return DirectionErrors(
        _masked(angle_between_deg(achieved.upper_arm, human.upper_arm), scored),
        _masked(angle_between_deg(achieved.forearm, human.forearm), scored),
        _masked(
            angle_between_deg(achieved.bend_dir, human.bend_dir),
            scored & (human.bend_weight >= BEND_OBSERVABLE),
        ),
        _masked(np.rad2deg(np.abs(achieved.flexion_rad - human.flexion_rad)), scored),
        _masked(rotation_angle_deg(palm_target, palm_achieved), palm_scored),
    )


def _achieved(robot: RobotKinematics, q_arms: FloatArray) -> tuple[ArmFeatures, ArmGeometry]:
    feats = robot.features_batch(q_arms)
    return feats, arm_geometry(feats.shoulder, feats.elbow, feats.wrist)


def _calibration(
    targets: GeometricTargets,
    palms: FloatArray,
    human: ArmGeometry,
    motion: HumanMotion,
    robot: RobotKinematics,
) -> FloatArray:
    """(H, 3, 3) C of eq. (11) the targets recorded, or the automatic one for an extractor
    that records none (so a third-party extractor is scored against the same rule)."""
    if targets.palm_calibration_robot is not None:
        return targets.palm_calibration_robot
    return calibrate(
        palms,
        robot.reference_features.palm_rotation,
        AUTO,
        arm=ArmDirections(human.upper_arm, human.forearm),
        reference=reference_arm(robot),
        hand_confidence=motion.hand_valid.astype(np.float64),
        valid=motion.valid,
    ).rotation


def retarget_errors(
    motion: HumanMotion,
    q_arms: FloatArray,
    robot: RobotKinematics,
    targets: GeometricTargets,
) -> RetargetErrors:
    """Geometric errors of the robot motion q_arms (T, A) against the human motion, in the
    frame of the run's targets (``targets.camera_to_robot``) with their palm calibration."""
    A = targets.camera_to_robot_rotations()
    human = arm_geometry(
        apply(A, motion.shoulders), apply(A, motion.elbows), apply(A, motion.wrists)
    )
    feats, achieved = _achieved(robot, q_arms)
    scored = targets.active & motion.valid[:, None]
    palms = apply_rotations(A, palm_frames(motion.hands))
    palm_ref = _calibration(targets, palms, human, motion, robot)[None] @ palms
    errors = _geometry_errors(
        human, achieved, palm_ref, feats.palm_rotation, scored, scored & motion.hand_valid
    )
    rel_h = human_bilateral_relation(motion.shoulders, motion.wrists, targets.frame, A)
    # The robot relation is normalised by the reference shoulder width, as in the solver's
    # objective (a robot's shoulder frames may move with its arms).
    ref_shoulders = np.broadcast_to(robot.reference_features.shoulder, feats.shoulder.shape)
    rel_r = bilateral_relation(ref_shoulders, feats.wrist)
    return RetargetErrors(
        *errors,
        relation_human=rel_h.relation,
        relation_robot=rel_r.relation,
        both_raised=np.all(raised_arms(human.forearm, BILATERAL_RAISED_DEG), axis=1),
    )


def truth_errors(
    truth: GroundTruth,
    motion: HumanMotion,
    q_arms: FloatArray,
    robot: RobotKinematics,
    targets: GeometricTargets,
    frame: str,
) -> DirectionErrors:
    """(T, H) errors [deg] of the robot against the TRUE human geometry (upper arm,
    forearm, bend, flexion, palm), the truth in ``frame``: ``torso`` = the true torso
    frame (true shoulders and hips), ``camera`` = camera axes.

    The palm target is eq. (11) on the true hand frames, calibrated at the frames the run
    chose (``targets.calibration_frames``, with the arm-pose correction where the run
    applied it): an error in the run's calibration shows. Frames
    are scored where the run's own metrics score them (active arms of valid frames; palms
    where the hand was seen), so the two can be compared frame for frame.
    """
    t = truth.motion
    torso_robot = robot_torso_frame(robot.reference_features.shoulder)
    if frame == "torso":
        person = person_torso_frames(t.shoulders, t.hips).rotation_camera
    else:
        person = camera_torso_frames(t.frames)
    A = person_to_robot(person, torso_robot)
    human = arm_geometry(apply(A, t.shoulders), apply(A, t.elbows), apply(A, t.wrists))
    feats, achieved = _achieved(robot, q_arms)
    palms = apply_rotations(A, palm_frames(t.hands))
    ref_palm = robot.reference_features.palm_rotation
    ref_arm = reference_arm(robot)
    C = []
    for h, frames in enumerate(targets.calibration_frames):
        idx = list(frames or (0,))
        arm = ArmDirections(human.upper_arm[idx, h], human.forearm[idx, h])
        samples = calibration_samples(
            palms[idx, h],
            ref_palm[h],
            arm if targets.calibration_arm_corrected[h] else None,
            ArmDirections(ref_arm.upper_arm[h], ref_arm.forearm[h]),
        )
        C.append(rotation_median(samples))
    scored = targets.active & motion.valid[:, None] & t.valid[:, None]
    return _geometry_errors(
        human,
        achieved,
        np.stack(C)[None] @ palms,
        feats.palm_rotation,
        scored,
        scored & motion.hand_valid,
    )


def _nanmean(x: FloatArray) -> float:
    x = np.asarray(x, dtype=np.float64)
    return float(np.mean(x[np.isfinite(x)])) if np.isfinite(x).any() else float("nan")


def _nanp95(x: FloatArray) -> float:
    x = np.asarray(x, dtype=np.float64)
    return float(np.percentile(x[np.isfinite(x)], 95)) if np.isfinite(x).any() else float("nan")


def _mean_p95(
    prefix: str, fields: tuple[tuple[str, str], ...], errors: DirectionErrors | RetargetErrors
) -> dict[str, float]:
    out: dict[str, float] = {}
    for stem, attr in fields:
        series = getattr(errors, attr)
        out[f"{prefix}.{stem}_mean"] = _nanmean(series)
        out[f"{prefix}.{stem}_p95"] = _nanp95(series)
    return out


TRUTH_PREFIXES: dict[str, str] = {"torso": "truth", "camera": "truth.camera"}


def truth_retarget_metrics(
    truth: GroundTruth | None,
    motion: HumanMotion,
    q_arms: FloatArray,
    robot: RobotKinematics,
    targets: GeometricTargets,
) -> tuple[dict[str, float], dict[str, str]]:
    """``truth.{upper_arm,forearm,elbow_bend_dir,palm}_deg_{mean,p95}`` (true torso frame)
    and the same under ``truth.camera.`` (camera axes), with the reason for each NaN.

    ``q_arms`` (T, A) must be frame-aligned with the truth (before resampling)."""
    keys = [
        f"{prefix}.{stem}_{stat}"
        for prefix in TRUTH_PREFIXES.values()
        for stem, _ in TRUTH_METRICS
        for stat in ("mean", "p95")
    ]
    if truth is None:
        why = "no ground truth (the observer does not know the true motion)"
        return dict.fromkeys(keys, float("nan")), dict.fromkeys(keys, why)
    if truth.motion.frames != q_arms.shape[0]:
        why = f"ground truth has {truth.motion.frames} frames, the trajectory {q_arms.shape[0]}"
        return dict.fromkeys(keys, float("nan")), dict.fromkeys(keys, why)
    m: dict[str, float] = {}
    for frame, prefix in TRUTH_PREFIXES.items():
        errors = truth_errors(truth, motion, q_arms, robot, targets, frame)
        m.update(_mean_p95(prefix, TRUTH_METRICS, errors))
    reasons = {
        k: "no frame was scored (no active arm, observable elbow or seen hand)"
        for k, v in m.items()
        if not np.isfinite(v)
    }
    return m, reasons


def retarget_metrics(
    errors: RetargetErrors, active: np.ndarray, valid: np.ndarray
) -> tuple[dict[str, float], dict[str, str]]:
    """``retarget.*`` metrics and, for each NaN, the reason it is undefined."""
    m = _mean_p95("retarget", DIRECTION_METRICS, errors)
    reasons: dict[str, str] = {}
    bilateral = active.all(axis=1) & valid & errors.both_raised
    if bilateral.any():
        rh, rr = errors.relation_human[bilateral], errors.relation_robot[bilateral]
        m["retarget.wrist_sep_err"] = float(np.mean(np.abs(rr[:, 0] - rh[:, 0])))
        evaluable = np.abs(rh[:, 1]) >= HEIGHT_ORDER_MIN
        if evaluable.any():
            agree = np.sign(rr[evaluable, 1]) == np.sign(rh[evaluable, 1])
            m["retarget.height_order_agreement"] = float(np.mean(agree))
        else:
            m["retarget.height_order_agreement"] = float("nan")
            reasons["retarget.height_order_agreement"] = (
                f"no bilateral frame has a wrist height difference of at least "
                f"{HEIGHT_ORDER_MIN} shoulder widths"
            )
    else:
        m["retarget.wrist_sep_err"] = float("nan")
        m["retarget.height_order_agreement"] = float("nan")
        why = (
            "no frame with both arms raised: bilateral relations are defined only where both "
            "arms are active and out of the resting posture"
        )
        reasons["retarget.wrist_sep_err"] = why
        reasons["retarget.height_order_agreement"] = why
    for key, value in m.items():
        if not np.isfinite(value) and key not in reasons:
            reasons[key] = "no frame was scored (no active arm, observable elbow or seen hand)"
    return m, reasons
