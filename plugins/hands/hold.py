"""``hands=none``: both hands hold the robot's reference handshape (no hand adaptation)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from retarget_framework.plugins import ConfigEntry
from retarget_framework.robot import RobotKinematics
from retarget_framework.stages.hand_adapter import HandAdapter
from retarget_framework.types import HandCommands, HumanMotion


@dataclass
class HoldReferenceConfig:
    _target_: str = "retarget_plugins.hands.hold.HoldReference"


class HoldReference(HandAdapter):
    def adapt(self, motion: HumanMotion, robot: RobotKinematics) -> HandCommands:
        T = motion.frames
        hands = robot.description.hands
        channels = np.stack(
            [np.tile(np.asarray(h.preset(h.reference_state)), (T, 1)) for h in hands], axis=1
        )
        states = tuple((h.reference_state,) * T for h in hands)
        return HandCommands(channels=channels, states_raw=None, states=(states[0], states[1]))


def config_entries() -> list[ConfigEntry]:
    return [ConfigEntry("hands", "none", HoldReferenceConfig, "hold the reference handshape")]
