"""Retargeting metrics of the paper's section VI, measured on a finished trajectory.

The evaluation reference is computed here from the reconstructed human motion with the
paper's definitions (relative palm calibration included), independently of the target
extractor that produced the trajectory: the ablation baselines are measured against the
same reference as the full method.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from retarget_framework.geometry import (
    angle_between_deg,
    arm_geometry,
    bilateral_relation,
    camera_to_robot,
    image_bilateral_relation,
    palm_targets,
    raised_arms,
    rotation_angle_deg,
)
from retarget_framework.robot import RobotKinematics
from retarget_framework.types import FloatArray, HumanMotion

HEIGHT_ORDER_MIN = 0.05  # |r_y| below this (shoulder widths) has no meaningful order
BILATERAL_RAISED_DEG = 30.0  # both forearms this far from hanging: relation evaluable
BEND_OBSERVABLE = 0.5  # bending direction is scored where its observability ≥ this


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


def retarget_errors(
    motion: HumanMotion,
    q_arms: FloatArray,
    robot: RobotKinematics,
    active: np.ndarray,
    calibration_frame: int = 0,
) -> RetargetErrors:
    """Geometric errors of the robot motion q_arms (T, A) against the human motion."""
    human = arm_geometry(
        camera_to_robot(motion.shoulders),
        camera_to_robot(motion.elbows),
        camera_to_robot(motion.wrists),
    )
    feats = robot.features_batch(q_arms)
    achieved = arm_geometry(feats.shoulder, feats.elbow, feats.wrist)
    scored = active & motion.valid[:, None]

    def masked(err: FloatArray, mask: np.ndarray) -> FloatArray:
        return np.where(mask, err, np.nan)

    palm_ref = palm_targets(motion.hands, robot.reference_features.palm_rotation, calibration_frame)
    palm_err = rotation_angle_deg(palm_ref, feats.palm_rotation)
    rel_h = image_bilateral_relation(motion.shoulders, motion.wrists)  # eq. (7): image space
    # The robot relation is normalised by the reference shoulder width, as in the solver's
    # objective (a robot's shoulder frames may move with its arms).
    ref_shoulders = np.broadcast_to(robot.reference_features.shoulder, feats.shoulder.shape)
    rel_r = bilateral_relation(ref_shoulders, feats.wrist)
    return RetargetErrors(
        upper_arm_deg=masked(angle_between_deg(achieved.upper_arm, human.upper_arm), scored),
        forearm_deg=masked(angle_between_deg(achieved.forearm, human.forearm), scored),
        bend_deg=masked(
            angle_between_deg(achieved.bend_dir, human.bend_dir),
            scored & (human.bend_weight >= BEND_OBSERVABLE),
        ),
        flexion_deg=masked(np.rad2deg(np.abs(achieved.flexion_rad - human.flexion_rad)), scored),
        palm_deg=masked(palm_err, scored & motion.hand_valid),
        relation_human=rel_h.relation,
        relation_robot=rel_r.relation,
        both_raised=np.all(raised_arms(human.forearm, BILATERAL_RAISED_DEG), axis=1),
    )


def _nanmean(x: FloatArray) -> float:
    x = np.asarray(x, dtype=np.float64)
    return float(np.mean(x[np.isfinite(x)])) if np.isfinite(x).any() else float("nan")


def retarget_metrics(
    errors: RetargetErrors, active: np.ndarray, valid: np.ndarray
) -> tuple[dict[str, float], dict[str, str]]:
    """``retarget.*`` metrics and, for each NaN, the reason it is undefined."""
    m = {
        "retarget.upper_arm_deg_mean": _nanmean(errors.upper_arm_deg),
        "retarget.forearm_deg_mean": _nanmean(errors.forearm_deg),
        "retarget.elbow_bend_dir_deg_mean": _nanmean(errors.bend_deg),
        "retarget.elbow_flexion_deg_mean": _nanmean(errors.flexion_deg),
        "retarget.palm_deg_mean": _nanmean(errors.palm_deg),
    }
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
