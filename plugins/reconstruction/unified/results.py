"""The reconstruction's result and model state: a :class:`HumanMotion` from model
landmarks, the stored params, and the landmarks regenerated from them."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager

import numpy as np
import torch

from retarget_framework.stages.human_model import BODY_LANDMARKS, HumanLandmarks, HumanModel
from retarget_framework.types import BODY_KEYPOINTS, HumanMotion, Observations
from retarget_plugins.reconstruction.configs import CAM_INCREMENTS, HAND_CONFIDENCE, NON_MODEL_KEYS
from retarget_plugins.reconstruction.framewise import observed_hips

_KP = {name: i for i, name in enumerate(BODY_KEYPOINTS)}


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Torch runs on ``n`` threads inside the block."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def motion_from_landmarks(
    obs: Observations,
    landmarks: HumanLandmarks,
    cam: torch.Tensor,
    *,
    params: dict[str, np.ndarray],
    notes: tuple[str, ...],
    model_state: Mapping[str, np.ndarray] | None = None,
) -> HumanMotion:
    """A :class:`HumanMotion` from model landmarks (camera [m]) shifted by ``cam`` (T, 3)."""
    body = (landmarks.body + cam[:, None]).detach().cpu().numpy().astype(np.float64)
    hands = (landmarks.hands + cam[:, None, None]).detach().cpu().numpy().astype(np.float64)
    rows = {name: i for i, name in enumerate(BODY_LANDMARKS)}

    def pair(joint: str) -> np.ndarray:
        return np.stack([body[:, rows[f"left_{joint}"]], body[:, rows[f"right_{joint}"]]], 1)

    seen = params[HAND_CONFIDENCE] > 0
    if obs.init_hand_3d is not None:
        seen = seen | np.all(np.isfinite(obs.init_hand_3d), axis=(2, 3))
    valid = obs.valid.copy()
    if not _body_seen(obs):
        # A hand close-up: the model's arms were posed to carry the hands (so the fit
        # need not bend the fingers to make up their orientation), but they are not an
        # observation of the person's arms. No frame has a trustworthy body, so no arm
        # is retargeted: the robot's arms stay at the reference, its hands follow.
        valid[:] = False
        notes = (
            *notes,
            "no body in any frame: arms held at the reference posture, hands retargeted "
            "from the hand observations only",
        )
    return HumanMotion(
        hips=observed_hips(obs, cam.detach().cpu().numpy().astype(np.float64)),
        sequence=obs.sequence,
        fps=obs.fps,
        shoulders=pair("shoulder"),
        elbows=pair("elbow"),
        wrists=pair("wrist"),
        hands=hands,
        valid=valid,
        hand_valid=seen & obs.valid[:, None],
        neck=body[:, rows["neck"]],
        params=params,
        model_state=dict(model_state or {}),
        notes=notes,
    )


def _body_seen(obs: Observations) -> bool:
    """Some valid frame has a frame-wise 3D shoulder, elbow and wrist on both sides."""
    if obs.init_body_3d is None:
        return False
    joints = [_KP[f"{s}_{j}"] for s in ("left", "right") for j in ("shoulder", "elbow", "wrist")]
    return bool(np.any(obs.valid & np.all(np.isfinite(obs.init_body_3d[:, joints]), axis=(1, 2))))


def store_params(
    inputs: dict[str, torch.Tensor], cam: torch.Tensor, conf: np.ndarray
) -> dict[str, np.ndarray]:
    out = {k: v.detach().cpu().numpy().astype(np.float64) for k, v in inputs.items()}
    out[CAM_INCREMENTS] = cam.detach().cpu().numpy().astype(np.float64)
    out[HAND_CONFIDENCE] = conf
    return out


def regenerate(
    model: HumanModel,
    params: Mapping[str, np.ndarray],
    state: Mapping[str, np.ndarray] | None = None,
) -> HumanLandmarks:
    """Landmarks (camera [m], camera increments applied) of a motion's stored params.

    The inverse of what :class:`Unified` stores: the model inputs and the camera
    increments added to every landmark, with the model holding the motion's constants
    ``state`` (``HumanMotion.model_state``, :meth:`HumanModel.with_state`).
    """
    if state:
        model = model.with_state(state)
    dtype = getattr(model, "dtype", torch.float64)
    inputs = {
        k: torch.as_tensor(v, dtype=dtype) for k, v in params.items() if k not in NON_MODEL_KEYS
    }
    # One thread, as in the optimisation: a long sequence's ops are big enough for torch
    # to split them over two, which is several times slower on a 2-core machine
    # (benchmarks/reconstruction.py, "Measured").
    with torch.no_grad(), torch_threads(1):
        lm = model.forward(inputs)
    cam = torch.as_tensor(params.get(CAM_INCREMENTS, np.zeros((lm.body.shape[0], 3))), dtype=dtype)
    return HumanLandmarks(body=lm.body + cam[:, None], hands=lm.hands + cam[:, None, None])
