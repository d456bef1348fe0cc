"""Unitree G1 (29 DoF, three-finger dexterous hands) as an out-of-tree robot plugin.

The description is ``example-robot-data``'s ``g1_29dof_with_hand_rev_1_0.urdf``; this
package adds only semantics (and, in :mod:`retarget_g1.derive`, the named frames):

- upper body only: the legs and the waist are locked at the standing reference (all
  zero), the pelvis is the fixed base (Pinocchio's ``buildModelFromUrdf`` fixes the URDF
  root), so the robot base axes are the pelvis's (x forward, y left, z up);
- two 7-DoF arms (shoulder pitch, roll, yaw, elbow, wrist roll, pitch, yaw);
- two seven-joint hands whose command channels are their joints (no coupling): thumb
  rotation, thumb proximal, thumb distal, index proximal, index distal, middle proximal,
  middle distal — 14 + 14 = 28 commands per frame;
- handshape presets realised on that hand. It has no ring or little finger, so "three"
  (thumb, index, middle out; ring, little folded) is the open hand and "four" (four
  fingers out, thumb folded) is "two"; those are declared as ``substitutes``, and the
  framework writes them into every run's report.

Preset values are given once as *closing* amounts; each hand's joint values are those
times its :data:`CLOSING_SIGN` (the hands' flexion axes are mirrored).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from retarget_framework.plugins import ConfigEntry, hookimpl
from retarget_framework.robot import Robot, RobotDescription, build_description
from retarget_framework.types import SIDES
from retarget_g1.derive import derived_urdf, frame_name, share_dir

ROBOT_NAME = "g1"
ARM_JOINTS = (
    "shoulder_pitch",
    "shoulder_roll",
    "shoulder_yaw",
    "elbow",
    "wrist_roll",
    "wrist_pitch",
    "wrist_yaw",
)
HAND_CHANNELS = (
    "hand_thumb_0",  # thumb rotation about its own long axis
    "hand_thumb_1",  # thumb proximal flexion
    "hand_thumb_2",  # thumb distal flexion
    "hand_index_0",
    "hand_index_1",
    "hand_middle_0",
    "hand_middle_1",
)
# Sign of "closing" per channel and side, read off the URDF's joint axes and limits. The
# hands are mirror images through their palm link's x-z plane: the flexion axes (z) flip,
# the thumb rotation axis (y, normal to the mirror plane) does not.
CLOSING_SIGN = {
    "left": (1.0, 1.0, 1.0, -1.0, -1.0, -1.0, -1.0),
    "right": (1.0, -1.0, -1.0, 1.0, 1.0, 1.0, 1.0),
}
LEG_JOINTS = ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
WAIST_JOINTS = ("waist_yaw", "waist_roll", "waist_pitch")
# The elbow angle at which the forearm (elbow -> wrist centre) is in line with the upper
# arm (shoulder -> elbow centre) [rad]. The G1's elbow zero is a right angle (forearm
# forward) and positive extends; the elbow centre sits 15.8 mm in front of the shoulder
# yaw axis (upper arm tilted atan(15.8/191.5)) and 10 mm above the wrist roll axis
# (forearm tilted atan(10/138)), so straight is π/2 minus both tilts.
ELBOW_STRAIGHT_RAD = 1.41622
RELAXED_FLEXION_RAD = 0.15  # reference elbow flexion (matches the Haier S01)


def arm_joint_names(side: str) -> tuple[str, ...]:
    return tuple(f"{side}_{j}_joint" for j in ARM_JOINTS)


def hand_channel_names(side: str) -> tuple[str, ...]:
    return tuple(f"{side}_{c}_joint" for c in HAND_CHANNELS)


def locked_joints() -> dict[str, float]:
    """Legs and waist at the standing reference (straight legs, upright torso) [rad]."""
    locked = {f"{side}_{j}_joint": 0.0 for side in SIDES for j in LEG_JOINTS}
    locked.update({f"{j}_joint": 0.0 for j in WAIST_JOINTS})
    return locked


def collision_links(side: str) -> tuple[str, ...]:
    return tuple(
        f"{side}_{link}_link"
        for link in ("shoulder_yaw", "elbow", "wrist_roll", "wrist_yaw", "hand_palm")
    )


def default_reference() -> dict[str, float]:
    """Arms relaxed at the sides [rad]: elbows flexed by 0.15 rad, upper arms abducted
    0.08 rad so the arms clear the torso, wrists neutral (palms toward the thighs)."""
    reference = {name: 0.0 for side in SIDES for name in arm_joint_names(side)}
    reference["left_shoulder_roll_joint"] = 0.08  # roll about +x: outward on the left
    reference["right_shoulder_roll_joint"] = -0.08
    reference["left_elbow_joint"] = ELBOW_STRAIGHT_RAD - RELAXED_FLEXION_RAD
    reference["right_elbow_joint"] = ELBOW_STRAIGHT_RAD - RELAXED_FLEXION_RAD
    return reference


def default_closing() -> dict[str, list[float]]:
    """Handshape presets as closing amounts [rad], channels as in
    :data:`HAND_CHANNELS`. Thumb rotation + turns the thumb's curl toward the middle
    finger; thumb proximal − swings the thumb back, away from the fingers."""
    return {
        "open": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        "fist": [0.0, 0.9, 1.1, 1.4, 1.5, 1.4, 1.5],
        "one": [0.5, 0.8, 1.0, 0.0, 0.0, 1.4, 1.5],  # index out, thumb holds the middle
        "two": [0.0, 0.9, 1.2, 0.0, 0.0, 0.0, 0.0],  # index and middle out, thumb folded
        "thumb": [0.0, -0.4, 0.0, 1.4, 1.5, 1.4, 1.5],  # thumb up, fingers closed
        "grasp": [0.0, 0.5, 0.6, 0.8, 0.8, 0.8, 0.8],  # power grasp, thumb opposed
    }


def default_substitutes() -> dict[str, str]:
    """States the three-finger hand cannot form -> the nearest shape it can."""
    return {
        "three": "open",  # thumb, index, middle out: with no ring/little, the open hand
        "four": "two",  # four fingers out, thumb folded: both fingers out, thumb folded
    }


def side_presets(closing: Mapping[str, Sequence[float]], side: str) -> dict[str, list[float]]:
    """Joint values [rad] of one hand from the closing amounts."""
    sign = CLOSING_SIGN[side]
    return {
        state: [s * float(v) for s, v in zip(sign, values, strict=True)]
        for state, values in closing.items()
    }


@dataclass
class G1Config:
    """Structured config of ``+robot=g1``.

    Attributes:
        reference: arm joint -> angle [rad] of the reference pose (every frame's IK start
            and the idle arm's pose); joints left out are 0.
        closing: handshape state -> seven closing amounts [rad], shared by both hands
            (each hand's joint values are these times its :data:`CLOSING_SIGN`).
        substitutes: state the hand cannot form -> preset used instead.
        reference_state: the hands' preset in the reference pose.
        locked: joints held fixed (legs, waist) [rad].
    """

    _target_: str = "retarget_g1.G1"
    reference: dict[str, float] = field(default_factory=default_reference)
    closing: dict[str, list[float]] = field(default_factory=default_closing)
    substitutes: dict[str, str] = field(default_factory=default_substitutes)
    reference_state: str = "open"
    locked: dict[str, float] = field(default_factory=locked_joints)


def _plain(value: Any) -> Any:
    """OmegaConf containers -> plain dicts and lists."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, Sequence) and not isinstance(value, str):
        return [_plain(v) for v in value]
    return value


class G1(Robot):
    """The Unitree G1 upper body with hands; keyword arguments are :class:`G1Config`'s."""

    def __init__(
        self,
        reference: Mapping[str, float] | None = None,
        closing: Mapping[str, Sequence[float]] | None = None,
        substitutes: Mapping[str, str] | None = None,
        reference_state: str = "open",
        locked: Mapping[str, float] | None = None,
    ) -> None:
        self.reference = {k: float(v) for k, v in _plain(reference or default_reference()).items()}
        self.closing = {
            k: [float(x) for x in v] for k, v in _plain(closing or default_closing()).items()
        }
        self.substitutes = dict(
            _plain(default_substitutes() if substitutes is None else substitutes)
        )
        self.reference_state = reference_state
        self.locked = {k: float(v) for k, v in _plain(locked or locked_joints()).items()}

    def description(self) -> RobotDescription:
        return build_description(
            name=ROBOT_NAME,
            urdf_path=derived_urdf(),
            arms=[
                {
                    "joints": arm_joint_names(side),
                    "shoulder_frame": frame_name(side, "shoulder"),
                    "elbow_frame": frame_name(side, "elbow"),
                    "wrist_frame": frame_name(side, "wrist"),
                    "palm_frame": frame_name(side, "palm"),
                    "collision_links": collision_links(side),
                }
                for side in SIDES
            ],
            hands=[
                {
                    "channels": hand_channel_names(side),
                    "presets": side_presets(self.closing, side),
                    "substitutes": self.substitutes,
                    "reference_state": self.reference_state,
                }
                for side in SIDES
            ],
            reference=self.reference,
            locked=self.locked,
            package_dirs=(share_dir(),),
            notes=(
                "g1: upper body only; legs and waist locked at the standing reference "
                "(pelvis fixed)",
            ),
        )


@hookimpl
def retarget_framework_register() -> list[ConfigEntry]:
    return [
        ConfigEntry(
            group="robot",
            name=ROBOT_NAME,
            node=G1Config,
            description="Unitree G1 upper body: 7-DoF arms, seven-joint three-finger hands "
            "(28 commands; example-robot-data)",
        )
    ]
