"""Palm calibration of eq. (11), chosen from evidence instead of trusting frame 0.

Eq. (11) maps the human palm onto the robot's through one calibration frame t0, where the
person is assumed to be in the robot's reference posture:

    R*(t) = C · R_human(t),   C = R_robot_reference · R_human(t0)ᵀ

Every later palm target inherits whatever is wrong at t0: a clip that starts with the
fists at the face rotates every palm by the wrist's angle there, and landmark noise at
t0 becomes a constant offset. ``calibration_frame=auto`` picks the frames where the
evidence for "this is the reference posture" is best and combines them:

1. the arm's distance from the robot's reference: the larger of the upper-arm and
   forearm angles between the person (in the target frame) and the robot at its
   reference configuration; frames within :data:`NEAR_REFERENCE_DEG` are *near*;
2. *trusted* frames: the body is valid, the hand seen with confidence of at least
   :data:`MIN_HAND_CONFIDENCE`, and its palm frame steady: within
   :data:`MAX_PALM_JITTER_DEG` of its own temporally smoothed course (a hand whose
   orientation jumps between neighbouring frames is uncertain, whatever its confidence);
3. the near and trusted frames, at most :data:`MAX_FRAMES` of them (the nearest); else
   the near frames where the hand is seen at all; else the :data:`FALLBACK_FRAMES`
   nearest trusted (or seen) frames, elbows bent where possible -- each fallback with a
   note saying what was weak;
4. C is the geodesic L1 median (:func:`~retarget_framework.rotations.rotation_median`)
   of the per-frame ``R_robot_reference · R_human(t)ᵀ``, weighted by hand confidence: one
   wrongly oriented frame among several cannot pull it. Frames far from the reference
   (real signing clips often show the hands only when they are raised) are corrected for
   the arm's pose: the robot palm they correspond to is the reference palm turned with the
   forearm (:func:`calibration_samples`), so a raised arm does not turn every palm target
   by the angle between the raised and the resting arm.

An integer ``calibration_frame`` keeps the paper's single frame.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from retarget_framework.errors import ConfigError
from retarget_framework.geometry import angle_between_deg, rotation_angle_deg, unit
from retarget_framework.robot import RobotKinematics
from retarget_framework.rotations import nearest_rotation, rotation_median, smooth_rotations
from retarget_framework.temporal import frame_ranges
from retarget_framework.types import SIDES, FloatArray

AUTO = "auto"
MIN_HAND_CONFIDENCE = 0.5
MAX_PALM_JITTER_DEG = 10.0  # [deg] from the palm's smoothed course (σ = JITTER_SIGMA)
JITTER_SIGMA_FRAMES = 2.0
NEAR_REFERENCE_DEG = 20.0  # [deg] arm directions this close to the reference qualify
MAX_FRAMES = 60  # the nearest this many qualifying frames are combined
FALLBACK_FRAMES = 5  # with none near the reference, the nearest this many eligible ones
MIN_CORRECTED_FLEXION_DEG = 20.0  # elbow bend that defines the forearm frame well enough


def check_calibration_frame(value: Any, option: str = "targets.calibration_frame") -> int | str:
    """``auto`` or a frame index >= 0 (bools and other strings are refused)."""
    if isinstance(value, str) and value == AUTO:
        return AUTO
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ConfigError(f"{option} must be 'auto' or a frame index >= 0, got {value!r}")
    if value < 0:
        raise ConfigError(f"{option} must be 'auto' or a frame index >= 0, got {value}")
    return int(value)


class PalmCalibration(NamedTuple):
    """The calibration of eq. (11) per side and the evidence behind it."""

    rotation: FloatArray  # (H, 3, 3) C: R*(t) = C[h] · R_human(t), both in the robot base
    frames: tuple[tuple[int, ...], tuple[int, ...]]  # per side, the frames combined
    distance_deg: FloatArray  # (H,) largest arm angle from the reference over those frames
    notes: tuple[str, ...]
    # Per side: the frames were far from the reference and the arm's pose there was
    # corrected for (:func:`calibration_samples`).
    arm_corrected: tuple[bool, bool] = (False, False)

    def describe(self) -> str:
        """One line for the report: which frames, how far from the reference."""
        parts = [
            f"{side} {_ranges(frames)} (arm within {self.distance_deg[h]:.1f}° of the robot's "
            "reference" + ("; its pose corrected for" if self.arm_corrected[h] else "") + ")"
            for h, (side, frames) in enumerate(zip(SIDES, self.frames, strict=True))
        ]
        return "palm calibration frames: " + "; ".join(parts)


def _ranges(frames: tuple[int, ...]) -> str:
    if not frames:
        return "none"
    mask = np.zeros(max(frames) + 1, dtype=bool)
    mask[list(frames)] = True
    return f"{len(frames)} frame(s) {frame_ranges(mask)}"


def reference_distance_deg(
    upper_arm_robot: FloatArray,
    forearm_robot: FloatArray,
    reference_upper_arm: FloatArray,
    reference_forearm: FloatArray,
) -> FloatArray:
    """(T, H) the larger of the upper-arm and forearm angles to the reference [deg]."""
    up = angle_between_deg(
        upper_arm_robot, np.broadcast_to(reference_upper_arm, upper_arm_robot.shape)
    )
    fore = angle_between_deg(forearm_robot, np.broadcast_to(reference_forearm, forearm_robot.shape))
    return np.maximum(up, fore)


class ArmDirections(NamedTuple):
    """Upper-arm and forearm unit directions (..., H, 3) in the robot base."""

    upper_arm: FloatArray
    forearm: FloatArray


def reference_arm(robot: RobotKinematics) -> ArmDirections:
    """(H, 3) the robot's arm directions at its reference configuration."""
    ref = robot.reference_features
    return ArmDirections(unit(ref.elbow - ref.shoulder), unit(ref.wrist - ref.elbow))


def forearm_frames(arm: ArmDirections) -> FloatArray:
    """(..., 3, 3) frames fixed in the forearm: x along it, z the elbow's hinge axis
    (upper arm × forearm), y = z × x. A hinge elbow keeps z fixed in both links, so with
    the distal joints held the palm turns rigidly with this frame."""
    x = unit(arm.forearm)
    z = unit(np.asarray(np.cross(arm.upper_arm, arm.forearm), dtype=np.float64))
    return np.stack([x, np.cross(z, x), z], axis=-1)


def calibration_samples(
    palms_robot: FloatArray,
    robot_reference_palm: FloatArray,
    arm: ArmDirections | None = None,
    reference: ArmDirections | None = None,
) -> FloatArray:
    """Per-frame calibrations (n, 3, 3) of one side from its palms (n, 3, 3).

    Plain eq. (11): ``R_robot_reference · R_human(t)ᵀ`` (the person is in the robot's
    reference posture at t). With ``arm`` (n, 3) directions at those frames and the
    robot's ``reference`` (3,) ones, the arm's pose is corrected for: the robot palm at t
    is the reference palm turned with the forearm, ``F_person(t) · F_referenceᵀ ·
    R_robot_reference`` (:func:`forearm_frames`), which assumes only that the person's
    wrist and forearm twist at t are the robot reference's, not the whole arm.
    """
    # Degenerate inputs (a hand collapsed onto its wrist, a straight elbow's undefined
    # hinge) are projected onto the nearest rotation, so every sample is one.
    palms = nearest_rotation(palms_robot)
    robot_palm = np.broadcast_to(robot_reference_palm, palms.shape)
    if arm is not None and reference is not None:
        person, ref = nearest_rotation(forearm_frames(arm)), forearm_frames(reference)
        robot_palm = person @ np.swapaxes(ref, -1, -2)[None] @ robot_reference_palm
    return robot_palm @ np.swapaxes(palms, -1, -2)


def calibrate(
    palms_robot: FloatArray,
    robot_reference_palm: FloatArray,
    setting: int | str,
    *,
    arm: ArmDirections,
    reference: ArmDirections,
    hand_confidence: FloatArray,
    valid: np.ndarray,
    sequence: str = "",
) -> PalmCalibration:
    """The calibration of eq. (11) for human palms ``palms_robot`` (T, H, 3, 3), already in
    the target frame, and the robot palms at its reference ``robot_reference_palm`` (H, 3, 3).

    ``setting`` is :data:`AUTO` or a frame index; ``arm`` (T, H, 3) the person's arm
    directions in the target frame and ``reference`` (H, 3) the robot's at its reference;
    ``hand_confidence`` (T, H) in [0, 1] (0 = not seen); ``valid`` (T,) frames with a
    trustworthy body.
    """
    T = palms_robot.shape[0]
    distance_deg = reference_distance_deg(
        arm.upper_arm, arm.forearm, reference.upper_arm, reference.forearm
    )
    if isinstance(setting, int):
        if not 0 <= setting < T:
            raise ConfigError(
                f"targets.calibration_frame={setting} is outside sequence {sequence!r} "
                f"(valid: 0..{T - 1} or 'auto')"
            )
        rotation = calibration_samples(palms_robot[setting], robot_reference_palm)
        return PalmCalibration(rotation, ((setting,), (setting,)), distance_deg[setting].copy(), ())
    flexion = np.rad2deg(np.arccos(np.clip(np.sum(arm.upper_arm * arm.forearm, -1), -1, 1)))
    rotations, chosen, distances, notes, corrected = [], [], [], [], []
    for h, side in enumerate(SIDES):
        picked, far, note = _choose_frames(
            palms_robot[:, h], distance_deg[:, h], hand_confidence[:, h], valid, flexion[:, h]
        )
        if note:
            notes.append(f"{side} palm calibration: {note}")
        side_arm = ArmDirections(arm.upper_arm[picked, h], arm.forearm[picked, h]) if far else None
        side_ref = ArmDirections(reference.upper_arm[h], reference.forearm[h])
        samples = calibration_samples(
            palms_robot[picked, h], robot_reference_palm[h], side_arm, side_ref
        )
        weights = np.maximum(hand_confidence[picked, h], 1e-3)
        rotations.append(rotation_median(samples, weights))
        chosen.append(tuple(int(f) for f in picked))
        distances.append(float(distance_deg[picked, h].max()))
        corrected.append(far)
    return PalmCalibration(
        np.stack(rotations),
        (chosen[0], chosen[1]),
        np.array(distances),
        tuple(notes),
        (corrected[0], corrected[1]),
    )


def _choose_frames(
    palms: FloatArray,
    distance_deg: FloatArray,
    confidence: FloatArray,
    valid: np.ndarray,
    flexion_deg: FloatArray,
) -> tuple[np.ndarray, bool, str]:
    """Frames (sorted) of one side for :data:`AUTO`, whether they are far from the
    reference (their arm pose is then corrected for), and a note when the evidence is weak.

    Nearness to the reference posture comes first (it is what eq. 11 assumes); among the
    near frames the trusted ones (confident, steady palm) are used if there are any.
    """
    finite = np.all(np.isfinite(palms), axis=(1, 2))
    # A palm frame from a hand collapsed onto its wrist is zero, not a rotation.
    proper = finite & (np.linalg.det(np.where(finite[:, None, None], palms, 0.0)) > 0.5)
    seen = valid & (confidence > 0) & proper
    if not seen.any():
        return (
            np.array([0]),
            False,
            "no frame has the hand seen with a valid body: frame 0 is used (its palm target "
            "has no weight)",
        )
    smooth = smooth_rotations(palms, JITTER_SIGMA_FRAMES, seen)
    jitter = rotation_angle_deg(palms, smooth)
    trusted = seen & (confidence >= MIN_HAND_CONFIDENCE) & (jitter <= MAX_PALM_JITTER_DEG)
    near = seen & (distance_deg <= NEAR_REFERENCE_DEG)

    def nearest(mask: np.ndarray, n: int) -> np.ndarray:
        idx = np.flatnonzero(mask)
        return np.sort(idx[np.argsort(distance_deg[idx], kind="stable")][:n])

    if (near & trusted).any():
        return nearest(near & trusted, MAX_FRAMES), False, ""
    if near.any():
        return (
            nearest(near, MAX_FRAMES),
            False,
            (
                f"the frames near the reference posture have the hand seen with confidence below "
                f"{MIN_HAND_CONFIDENCE} or an unsteady palm (more than {MAX_PALM_JITTER_DEG:.0f}° "
                "from its smoothed course); they are used all the same"
            ),
        )
    # Far from the reference: the arm's pose is corrected for through the forearm frame,
    # which needs a bent elbow to be defined.
    pool = trusted if trusted.any() else seen
    bent = pool & (flexion_deg >= MIN_CORRECTED_FLEXION_DEG)
    picked = nearest(bent if bent.any() else pool, FALLBACK_FRAMES)
    return (
        picked,
        True,
        (
            f"no frame with the hand seen has the arm within {NEAR_REFERENCE_DEG:.0f}° of the "
            f"robot's reference posture; calibrated on the {picked.size} nearest (up to "
            f"{distance_deg[picked].max():.0f}° away), their arm pose corrected for: this "
            "assumes the wrist and forearm twist there are the robot reference's"
        ),
    )
