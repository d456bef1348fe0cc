"""Reconstructors. ``framewise`` takes the frame-wise 3D initialisation as is (the paper's
SAM 3D Body baseline), bridging frames where it is missing."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from retarget_framework.errors import InputError
from retarget_framework.plugins import ConfigEntry
from retarget_framework.stages.reconstructor import Reconstructor
from retarget_framework.temporal import bridge_gaps, canonical_hands
from retarget_framework.types import BODY_KEYPOINTS, HumanMotion, Observations

_KP = {name: i for i, name in enumerate(BODY_KEYPOINTS)}


@dataclass
class FramewiseConfig:
    _target_: str = "retarget_plugins.reconstruction.framewise.Framewise"


class Framewise(Reconstructor):
    """The frame-wise 3D estimate, with invalid/missing frames bridged by interpolation.

    ``option`` is the name the errors give: the late-fusion baseline builds on this one
    and must not send its user to an option they did not choose.
    """

    def __init__(self, option: str = "framewise") -> None:
        self.option = option

    def reconstruct(self, observations: Observations) -> HumanMotion:
        obs = observations
        if obs.init_body_3d is None:
            raise InputError(
                f"sequence {obs.sequence!r}: reconstruction={self.option} needs a frame-wise 3D "
                f"initialisation, which sources {list(obs.sources)} do not provide; add a "
                "source with 3D keypoints (e.g. observer=sam3d_body) or choose another "
                "reconstruction"
            )
        body = obs.init_body_3d.copy()
        body[~obs.valid] = np.nan
        notes: list[str] = []  # observation notes reach the report on their own

        def joints(kind: str) -> np.ndarray:
            return np.stack([body[:, _KP[f"left_{kind}"]], body[:, _KP[f"right_{kind}"]]], axis=1)

        arms = np.concatenate([joints("shoulder"), joints("elbow"), joints("wrist")], axis=1)
        arms, arm_bridged = bridge_gaps(arms.reshape(obs.frames, -1))
        arms = arms.reshape(obs.frames, 6, 3)
        valid = obs.valid & np.all(np.isfinite(joints("wrist")), axis=(1, 2))
        if arm_bridged is None:
            if obs.init_hand_3d is None or not np.isfinite(obs.init_hand_3d).any():
                raise InputError(
                    f"sequence {obs.sequence!r}: no frame has shoulders, elbows and wrists in "
                    "3D, and no hand was seen either: nothing to retarget"
                    + (f" ({'; '.join(obs.notes)})" if obs.notes else "")
                )
            # Hands without a body (a hand close-up): the arms are held in a relaxed
            # posture, so they stay at the robot's reference, and the hands are retargeted.
            arms = np.broadcast_to(_relaxed_arms(obs.init_hand_3d), arms.shape).copy()
            arm_bridged = []
            valid = obs.valid.copy()
            notes.append(
                "no body in any frame: arms held at the reference posture, hands retargeted "
                "from the hand observations only"
            )
        notes += [f"arms bridged over frames {a}-{b}" for a, b in arm_bridged]
        shoulders, elbows, wrists = arms[:, 0:2], arms[:, 2:4], arms[:, 4:6]
        if obs.init_hand_3d is not None:
            hands_raw = obs.init_hand_3d.copy()
            hands_raw[~obs.valid] = np.nan
        else:
            hands_raw = np.full((obs.frames, 2, 21, 3), np.nan)
        hand_valid = np.all(np.isfinite(hands_raw), axis=(2, 3))
        hands = np.empty_like(hands_raw)
        for side in range(2):
            # Hands are bridged in wrist-local coordinates so a gap follows the arm.
            local = hands_raw[:, side] - hands_raw[:, side, :1]
            filled, spans = bridge_gaps(local.reshape(obs.frames, -1))
            if spans is None:
                hands[:, side] = canonical_hands(elbows[:, side], wrists[:, side], side)
                notes.append(f"{('left', 'right')[side]} hand never seen: held at a neutral hand")
                continue
            hands[:, side] = filled.reshape(obs.frames, 21, 3) + wrists[:, side, None]
            notes += [
                f"{('left', 'right')[side]} hand bridged over frames {a}-{b}" for a, b in spans
            ]
        neck = None
        if np.isfinite(body[:, _KP["neck"]]).any():
            neck_filled, _ = bridge_gaps(body[:, _KP["neck"]])
            neck = neck_filled
        return HumanMotion(
            hips=observed_hips(obs),
            sequence=obs.sequence,
            fps=obs.fps,
            shoulders=shoulders,
            elbows=elbows,
            wrists=wrists,
            hands=hands,
            valid=valid,
            hand_valid=hand_valid,
            neck=neck,
            notes=tuple(notes),
        )


MIN_HIP_CONFIDENCE = 0.5  # hips seen in 2D with less confidence than this are not used


def observed_hips(obs: Observations, shift_camera: np.ndarray | None = None) -> np.ndarray | None:
    """(T, 2, 3) frame-wise 3D hips [m, camera] (NaN where unseen or the frame is invalid),
    moved by a per-frame ``shift_camera`` (T, 3) [m]; None when no source gives them.

    Hips are not part of the human models' landmarks (the root is not optimised): the
    reconstruction carries the frame-wise estimate, moved with the body's camera
    translation, so targets can build the person's torso frame from it. A hip the 2D
    source saw with confidence below :data:`MIN_HIP_CONFIDENCE` is unseen: whole-body
    models still predict hips below a cropped frame (MediaPipe's world landmarks are even
    centred on them), and a guessed spine would tilt every target.
    """
    if obs.init_body_3d is None:
        return None
    rows = [_KP["left_hip"], _KP["right_hip"]]
    hips = obs.init_body_3d[:, rows].astype(np.float64)
    if obs.body_2d_conf is not None:
        hips[obs.body_2d_conf[:, rows] < MIN_HIP_CONFIDENCE] = np.nan
    if not np.isfinite(hips).any():
        return None
    if shift_camera is not None:
        hips = hips + shift_camera[:, None]
    hips[~obs.valid] = np.nan
    return hips


RELAXED_ARM_BODY = np.array(
    # Shoulders, elbows, wrists (left, right) of a relaxed person facing the camera, relative
    # to the shoulder midpoint, camera axes [m]: the person's left is the image's right (+x),
    # down is +y; elbows flexed ~10° forward (toward the camera, -z).
    [
        [0.19, 0.0, 0.0],
        [-0.19, 0.0, 0.0],
        [0.20, 0.30, 0.0],
        [-0.20, 0.30, 0.0],
        [0.21, 0.545, -0.045],
        [-0.21, 0.545, -0.045],
    ]
)


def _relaxed_arms(hands_3d: np.ndarray) -> np.ndarray:
    """(6, 3) relaxed arms placed at the hands' median depth, for hand-only input."""
    depth = float(np.nanmedian(hands_3d[..., 2])) if np.isfinite(hands_3d).any() else 2.5
    return RELAXED_ARM_BODY + np.array([0.0, -0.3, depth])


def config_entries() -> list[ConfigEntry]:
    return [
        ConfigEntry(
            "reconstruction",
            "framewise",
            FramewiseConfig,
            "frame-wise 3D initialisation taken as is (baseline), gaps bridged",
        )
    ]
