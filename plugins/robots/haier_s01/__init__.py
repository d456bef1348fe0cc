"""The Haier S01: a fixed-base dual-arm robot with two 7-DoF arms and six-channel hands.

The geometry and joint limits live in one table, :mod:`.generate_urdf`, which writes the
shipped ``haier_s01.urdf``. This module adds the semantics the framework needs: command
order, named frames, the relaxed reference pose and the handshape presets.

Hand channels are the angles [rad] of each finger's driving joint (0 = open, positive =
closing); both hands share the same preset values because their joint axes are mirrored.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from retarget_framework.plugins import ConfigEntry, hookimpl
from retarget_framework.robot import Robot, RobotDescription, build_description
from retarget_plugins.robots.haier_s01.generate_urdf import (
    ROBOT_NAME,
    SIDES,
    arm_joint_names,
    collision_links,
    hand_channel_names,
)

URDF_PATH = Path(__file__).with_name(f"{ROBOT_NAME}.urdf")


def default_reference() -> dict[str, float]:
    """Arms relaxed at the sides [rad]: elbows slightly flexed, upper arms slightly abducted
    so the arm clears the torso, wrists neutral (palm toward the thigh)."""
    reference = {name: 0.0 for side in SIDES for name in arm_joint_names(side)}
    reference["left_shoulder_roll_joint"] = 0.08  # roll is toward +y: outward on the left
    reference["right_shoulder_roll_joint"] = -0.08
    reference["left_elbow_joint"] = 0.15
    reference["right_elbow_joint"] = 0.15
    return reference


def default_presets() -> dict[str, list[float]]:
    """Handshape presets [rad], channels (thumb rotation, thumb bend, index, middle, ring,
    little). Thumb rotation 0 keeps the thumb in the palm plane; ~1.2 opposes it."""
    return {
        "open": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        "fist": [0.5, 0.8, 1.5, 1.5, 1.5, 1.5],
        "one": [0.9, 0.7, 0.0, 1.5, 1.5, 1.5],  # index extended, thumb holds the rest
        "two": [0.9, 0.7, 0.0, 0.0, 1.5, 1.5],  # index and middle
        "three": [0.0, 0.0, 0.0, 0.0, 1.5, 1.5],  # ASL three: thumb, index, middle
        "four": [1.1, 0.6, 0.0, 0.0, 0.0, 0.0],  # thumb folded across the palm
        "thumb": [0.0, 0.0, 1.5, 1.5, 1.5, 1.5],  # thumb up, fingers closed
        "grasp": [1.2, 0.4, 0.8, 0.8, 0.8, 0.8],  # power grasp, thumb opposed
    }


@dataclass
class HaierS01Config:
    """Structured config of ``+robot=haier_s01``.

    Attributes:
        reference: arm joint -> angle [rad] of the reference pose (every frame's IK start
            and the idle arm's pose in unilateral sequences); joints left out are 0.
        presets: handshape state -> six channel values [rad], shared by both hands.
        substitutes: state the hand cannot form -> preset used instead.
        reference_state: the hands' preset in the reference pose.
    """

    _target_: str = "retarget_plugins.robots.haier_s01.HaierS01"
    reference: dict[str, float] = field(default_factory=default_reference)
    presets: dict[str, list[float]] = field(default_factory=default_presets)
    substitutes: dict[str, str] = field(default_factory=dict)
    reference_state: str = "open"


def _plain(value: Any) -> Any:
    """OmegaConf containers -> plain dicts and lists (Hydra passes DictConfig/ListConfig)."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, Sequence) and not isinstance(value, str):
        return [_plain(v) for v in value]
    return value


class HaierS01(Robot):
    """The Haier S01 robot plugin; keyword arguments are :class:`HaierS01Config`'s fields."""

    def __init__(
        self,
        reference: Mapping[str, float] | None = None,
        presets: Mapping[str, Sequence[float]] | None = None,
        substitutes: Mapping[str, str] | None = None,
        reference_state: str = "open",
    ) -> None:
        self.reference: dict[str, float] = {
            k: float(v) for k, v in _plain(reference or default_reference()).items()
        }
        self.presets: dict[str, list[float]] = {
            k: [float(x) for x in v] for k, v in _plain(presets or default_presets()).items()
        }
        self.substitutes: dict[str, str] = dict(_plain(substitutes or {}))
        self.reference_state = reference_state

    def description(self) -> RobotDescription:
        return build_description(
            name=ROBOT_NAME,
            urdf_path=URDF_PATH,
            arms=[
                {
                    "joints": arm_joint_names(side),
                    "shoulder_frame": f"{side}_shoulder",
                    "elbow_frame": f"{side}_elbow",
                    "wrist_frame": f"{side}_wrist",
                    "palm_frame": f"{side}_palm",
                    "collision_links": collision_links(side),
                }
                for side in SIDES
            ],
            hands=[
                {
                    "channels": hand_channel_names(side),
                    "presets": self.presets,
                    "substitutes": self.substitutes,
                    "reference_state": self.reference_state,
                }
                for side in SIDES
            ],
            reference=self.reference,
            package_dirs=(URDF_PATH.parent,),
        )


@hookimpl
def retarget_framework_register() -> list[ConfigEntry]:
    return [
        ConfigEntry(
            group="robot",
            name=ROBOT_NAME,
            node=HaierS01Config,
            description="Haier S01: fixed-base dual 7-DoF arms with six-channel hands "
            "(26 commands)",
        )
    ]
