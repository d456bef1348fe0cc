"""Random rig poses and the landmarks they form, and the tolerances the rig's test files
share (a helper of those tests, not a test module)."""

from __future__ import annotations

import numpy as np
import torch

from retarget_plugins.human import hand_block as hb
from retarget_plugins.human.rig.chain import ARM_LIMITS, R_FACING_CAMERA
from retarget_plugins.human.rig.model import RigHumanModel

ROUNDING = 1e-12  # [m] or [rad]: the same arithmetic in another order
GRAD_TOL = 1e-10  # relative to the gradient's largest entry
FIT_BODY_MM = 2.0  # mean body landmark error of the fit round trip [mm]
FIT_HAND_MM = 5.0  # mean hand landmark error of the fit round trip [mm]
LIMIT_INSET = 1e-3  # [rad] samples stay this far inside the limits


def _rotation(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    a = rng.uniform(-max_angle, max_angle)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def random_params(rng: np.random.Generator, T: int) -> dict[str, torch.Tensor]:
    """In-limit arms and hand DoFs; torsos turned up to 0.5 rad from facing the camera."""
    lo, hi = ARM_LIMITS[:, 0] + LIMIT_INSET, ARM_LIMITS[:, 1] - LIMIT_INSET
    arms = lo + (hi - lo) * rng.uniform(size=(T, 2, 10))
    dlo, dhi = hb.HAND_DOF_LIMITS[:, 0] + LIMIT_INSET, hb.HAND_DOF_LIMITS[:, 1] - LIMIT_INSET
    dofs = torch.as_tensor(dlo + (dhi - dlo) * rng.uniform(size=(T, 2, 27)))
    R = np.stack([_rotation(rng, 0.5) @ R_FACING_CAMERA for _ in range(T)])
    t = np.array([0.0, -0.3, 2.5]) + 0.2 * rng.normal(size=(T, 3))
    return {
        "arms": torch.as_tensor(arms),
        "hands": hb.encode(dofs),
        "root_rotation": torch.as_tensor(R),
        "root_translation": torch.as_tensor(t),
    }


def observed(params: dict[str, torch.Tensor], model: RigHumanModel) -> tuple[np.ndarray, ...]:
    """(body_3d (T, K, 3) in BODY_KEYPOINTS layout with hips, hands (T, 2, 21, 3))."""
    lm = model.forward(params)
    T = lm.body.shape[0]
    body = np.full((T, 10, 3), np.nan)
    body[:, 1:8] = lm.body.numpy()
    R, t = params["root_rotation"].numpy(), params["root_translation"].numpy()
    # Hips 0.5 m straight below the rest shoulders' midpoint (torso axes), so the torso
    # frame measured from the landmarks is the one they were made with.
    mid = model.shape.clavicle.mean(axis=0)
    for k, x in ((8, 0.1), (9, -0.1)):
        body[:, k] = t + np.einsum("tij,j->ti", R, mid + np.array([x, -0.5, 0.0]))
    return body, lm.hands.numpy()
