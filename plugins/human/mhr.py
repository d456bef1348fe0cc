"""``mhr``: Meta's MHR body model through its TorchScript asset (``mhr_model.pt``).

MHR's assets cannot be downloaded on the build machines (``formats.md`` §5); users who
have the file select this model with ``human=mhr human.model_path=/path/mhr_model.pt``.
The archive is loaded with ``torch.jit.load`` (TorchScript, never pickled Python) and
called as ``forward(identity (B, 45), model_params (B, 204), expression (B, 72)) ->
(verts (B, V, 3) [cm], skel_state (B, 127, 8))``, skel_state rows being position (3, cm),
quaternion (4) and scale (1), in MHR's world frame (Y up, +X the character's left,
+Z forward). Camera coordinates (OpenCV) are reached as SAM 3D Body does: flip y and z,
cm -> m, then add the camera-frame translation (``pred_cam_t``).

The optimisable blocks are the rig's: ``arms`` (T, 2, 10) go to model params 40-49 (left)
and 30-39 (right), ``hands`` (T, 2, 54) are decoded with MHR's own 54 -> 27 decode
(:func:`~retarget_plugins.human.hand_block.block_to_euler`, without the rig's limits:
MHR's joint frames are not the rig's) and written to 95-121 (left) and 68-94 (right).
Everything else (root, spine, neck, legs, scales) comes from the per-frame
``model_params`` input, the frame-wise SAM 3D Body estimate.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.stages.human_model import HumanLandmarks, HumanModel
from retarget_framework.types import N_HAND_LANDMARKS, Observations
from retarget_plugins.human import hand_block
from retarget_plugins.human.configs import (
    DEFAULT_ELBOW_JOINTS,
    DEFAULT_NECK_JOINT,
    DEFAULT_SHOULDER_JOINTS,
    DEFAULT_WRIST_JOINTS,
)
from retarget_plugins.human.rig.chain import ARM_MODEL_INDEX, N_ARM

N_IDENTITY = 45
N_MODEL_PARAMS = 204
N_EXPRESSION = 72
N_JOINTS = 127
SKEL_STATE_WIDTH = 8  # position (3), quaternion xyzw (4), scale (1)
CM_PER_M = 100.0
# MHR world (Y up, Z forward) -> OpenCV camera axes: a 180° turn about X.
MHR_TO_CAMERA_SIGNS = (1.0, -1.0, -1.0)


# Skeleton joint indices (formats.md §1.5, verified against SAM 3D Body's joint coords;
# the body's in configs.py); pairs are (left, right).
def _hand_joints(wrist: int, pinky0: int) -> list[int]:
    """OpenPose-21 skeleton joints of one hand (formats.md §1.5-1.6).

    After the wrist the skeleton lists pinky0-3 + null, ring1-3 + null, middle1-3 + null,
    index1-3 + null, thumb0-3 + null; OpenPose wants the wrist, then thumb, index, middle,
    ring, pinky from the base to the tip, and has no keypoint for pinky0 or thumb0.
    """
    pinky1, ring1, middle1, index1, thumb1 = (pinky0 + k for k in (1, 5, 9, 13, 18))
    chains = (thumb1, index1, middle1, ring1, pinky1)
    return [wrist, *(base + k for base in chains for k in range(4))]


DEFAULT_HAND_JOINTS = (_hand_joints(78, 79), _hand_joints(42, 43))  # (left, right), (2, 21)

# Observations.init_params keys (SAM 3D Body's own output names, formats.md §2).
INIT_MODEL_PARAMS = "mhr_model_params"  # (T, 204)
INIT_IDENTITY = "shape_params"  # (T, 45)
INIT_EXPRESSION = "expr_params"  # (T, 72)
INIT_CAMERA_TRANSLATION = "pred_cam_t"  # (T, 3) [m]

_DTYPES = {"float64": torch.float64, "float32": torch.float32}


class MHRHumanModel(HumanModel):
    """The :class:`HumanModel` interface over MHR's TorchScript model.

    Inputs of :meth:`forward` (frames first):

    - ``arms`` (T, 2, 10) or (T, 20) [rad], MHR's arm parameters, left side first;
    - ``hands`` (T, 2, 54) or (T, 108), continuous hand blocks (SAM 3D Body's
      ``hand_pose_mean + hand_pose_params``, see :func:`hand_block.sam3d_block`);
    - ``model_params`` (T, 204): the frame-wise parameters providing everything else;
    - optional ``identity`` (T, 45) or (45,), ``expression`` (T, 72) or (72,) (zeros),
      ``root_translation`` (T, 3) [m], added in camera coordinates (zeros).

    The archive is loaded and checked at construction when ``model_path`` is given, else
    on first use, so a wrong path fails before any sequence runs.
    """

    def __init__(
        self,
        model_path: str | None = None,
        dtype: str = "float32",
        neck_joint: int = DEFAULT_NECK_JOINT,
        shoulder_joints: Sequence[int] = DEFAULT_SHOULDER_JOINTS,
        elbow_joints: Sequence[int] = DEFAULT_ELBOW_JOINTS,
        wrist_joints: Sequence[int] = DEFAULT_WRIST_JOINTS,
        hand_joints: Sequence[Sequence[int]] | None = None,
    ) -> None:
        if dtype not in _DTYPES:
            raise ConfigError(f"human.dtype={dtype!r} is not one of {sorted(_DTYPES)}")
        self.dtype = _DTYPES[dtype]
        self.model_path = model_path
        pairs = {"shoulder_joints": shoulder_joints, "elbow_joints": elbow_joints,
                 "wrist_joints": wrist_joints}  # fmt: skip
        for name, pair in pairs.items():
            if len(pair) != 2:
                raise ConfigError(f"human.{name} must be (left, right), got {list(pair)}")
        body = [neck_joint, shoulder_joints[0], shoulder_joints[1], elbow_joints[0],
                elbow_joints[1], wrist_joints[0], wrist_joints[1]]  # fmt: skip
        hands = np.asarray(hand_joints if hand_joints is not None else DEFAULT_HAND_JOINTS)
        if hands.shape != (2, N_HAND_LANDMARKS):
            raise ConfigError(f"human.hand_joints must be (2, 21) indices, got {hands.shape}")
        every = np.concatenate([np.asarray(body), hands.ravel()])
        if every.min() < 0 or every.max() >= N_JOINTS:
            raise ConfigError(f"human joint indices must lie in [0, {N_JOINTS}), got {every}")
        self.body_joints = torch.as_tensor(body, dtype=torch.long)  # (7,) BODY_LANDMARKS
        self.hand_joints = torch.as_tensor(hands, dtype=torch.long)  # (2, 21)
        self._module: torch.jit.ScriptModule | None = None
        if model_path is not None:
            self._module = load_mhr(model_path)

    @property
    def module(self) -> torch.jit.ScriptModule:
        if self._module is None:
            if self.model_path is None:
                raise ConfigError(
                    "human=mhr needs human.model_path=<path of MHR's TorchScript mhr_model.pt> "
                    "(from the MHR release assets or the facebook/sam-3d-body-dinov3 repo); "
                    "without it, use human=rig"
                )
            self._module = load_mhr(self.model_path)
        return self._module

    def parameter_sizes(self) -> dict[str, int]:
        return {"arms": 2 * N_ARM, "hands": 2 * hand_block.N_HAND_BLOCK}

    def model_parameters(self, params: dict[str, torch.Tensor]) -> torch.Tensor:
        """(T, 204) MHR model parameters: ``model_params`` with the arm and hand blocks in."""
        missing = {"arms", "hands", "model_params"} - set(params)
        if missing:
            raise InputError(
                f"mhr forward is missing inputs {sorted(missing)}; it takes 'arms' (T, 2, 10), "
                "'hands' (T, 2, 54), 'model_params' (T, 204) and optionally 'identity', "
                "'expression', 'root_translation'"
            )
        base = params["model_params"]
        T = base.shape[0]
        if base.shape != (T, N_MODEL_PARAMS):
            raise InputError(f"mhr model_params has shape {tuple(base.shape)}, expected (T, 204)")
        arms = params["arms"].reshape(T, 2 * N_ARM).to(base.dtype)
        euler = hand_block.block_to_euler(params["hands"].reshape(T, 2, hand_block.N_HAND_BLOCK))
        index = torch.as_tensor(
            [
                *ARM_MODEL_INDEX[0],
                *ARM_MODEL_INDEX[1],
                *hand_block.HAND_DOF_MODEL_INDEX_LEFT,
                *hand_block.HAND_DOF_MODEL_INDEX_RIGHT,
            ]
        )
        values = torch.cat([arms, euler.reshape(T, -1).to(base.dtype)], dim=1)
        return base.index_copy(1, index, values)

    def forward(self, params: dict[str, torch.Tensor]) -> HumanLandmarks:
        full = self.model_parameters(params)
        T = full.shape[0]
        like = full.to(self.dtype)
        identity = _per_frame(params.get("identity"), T, N_IDENTITY, like, "identity")
        expression = _per_frame(params.get("expression"), T, N_EXPRESSION, like, "expression")
        _, skel_state = self.module(identity, like, expression)
        signs = torch.as_tensor(MHR_TO_CAMERA_SIGNS, dtype=full.dtype)
        joints = skel_state[..., :3].to(full.dtype) * signs / CM_PER_M  # (T, 127, 3) [m]
        if "root_translation" in params:
            joints = joints + params["root_translation"].to(full.dtype)[:, None, :]
        return HumanLandmarks(body=joints[:, self.body_joints], hands=joints[:, self.hand_joints])

    def initialise(self, observations: Observations) -> dict[str, torch.Tensor]:
        """Inputs from SAM 3D Body's per-frame outputs in ``Observations.init_params``.

        Frames whose model parameters are missing (invalid or non-finite) hold the nearest
        good frame; identity and expression are fixed to their median over good frames.
        """
        obs = observations
        if INIT_MODEL_PARAMS not in obs.init_params:
            raise InputError(
                f"sequence {obs.sequence!r}: human=mhr needs init_params[{INIT_MODEL_PARAMS!r}] "
                f"(T, 204) from a SAM 3D Body source; available: {sorted(obs.init_params)}"
            )
        mp = np.asarray(obs.init_params[INIT_MODEL_PARAMS], dtype=np.float64)
        if mp.shape != (obs.frames, N_MODEL_PARAMS):
            raise InputError(
                f"sequence {obs.sequence!r}: init_params[{INIT_MODEL_PARAMS!r}] has shape "
                f"{mp.shape}, expected ({obs.frames}, {N_MODEL_PARAMS})"
            )
        good = obs.valid & np.all(np.isfinite(mp), axis=1)
        if not good.any():
            raise InputError(f"sequence {obs.sequence!r}: no valid frame has MHR parameters")
        idx = np.arange(obs.frames)
        ok = idx[good]
        nearest = ok[np.abs(idx[:, None] - ok[None, :]).argmin(axis=1)]

        def fixed(key: str, size: int) -> np.ndarray:
            value = obs.init_params.get(key)
            if value is None:
                return np.zeros((obs.frames, size))
            v = np.asarray(value, dtype=np.float64).reshape(obs.frames, size)
            return np.broadcast_to(np.median(v[good], axis=0), (obs.frames, size)).copy()

        base = torch.as_tensor(mp[nearest])
        T = obs.frames
        cam = obs.init_params.get(INIT_CAMERA_TRANSLATION)
        cam_t = np.asarray(cam, dtype=np.float64)[nearest] if cam is not None else np.zeros((T, 3))
        arms = torch.stack([base[:, list(ARM_MODEL_INDEX[s])] for s in (0, 1)], dim=1)
        hand_index = (hand_block.HAND_DOF_MODEL_INDEX_LEFT, hand_block.HAND_DOF_MODEL_INDEX_RIGHT)
        euler = torch.stack([base[:, list(ix)] for ix in hand_index], dim=1)
        return {
            "arms": arms,
            "hands": hand_block.euler_to_block(euler),
            "model_params": base,
            "identity": torch.as_tensor(fixed(INIT_IDENTITY, N_IDENTITY)),
            "expression": torch.as_tensor(fixed(INIT_EXPRESSION, N_EXPRESSION)),
            "root_translation": torch.as_tensor(cam_t),
        }

    def __repr__(self) -> str:
        return f"MHRHumanModel(model_path={self.model_path!r})"


def _per_frame(
    value: torch.Tensor | None, T: int, size: int, like: torch.Tensor, name: str
) -> torch.Tensor:
    if value is None:
        return torch.zeros(T, size, dtype=like.dtype)
    v = value.to(like.dtype)
    if v.shape == (size,):
        return v.expand(T, size)
    if v.shape != (T, size):
        raise InputError(f"mhr {name} has shape {tuple(v.shape)}, expected ({T}, {size})")
    return v


def load_mhr(model_path: str | Path) -> torch.jit.ScriptModule:
    """Load and check an MHR TorchScript archive; errors name the path and what is wrong."""
    path = Path(model_path).expanduser()
    if not path.is_file():
        raise ConfigError(
            f"human.model_path={str(path)!r} does not exist; give the path of MHR's "
            "TorchScript asset mhr_model.pt, or use human=rig"
        )
    with warnings.catch_warnings():
        # MHR ships TorchScript only; torch.export cannot load it.
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            module = torch.jit.load(str(path), map_location="cpu")
        except Exception as exc:  # torch raises RuntimeError/ValueError for foreign files
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise InputError(f"{path}: not a TorchScript archive ({reason})") from exc
    schema = getattr(getattr(module, "forward", None), "schema", None)
    args = [a for a in schema.arguments if a.name != "self"] if schema is not None else []
    if len(args) != 3:
        raise InputError(
            f"{path}: forward takes {[a.name for a in args]}; MHR's takes three tensors "
            "(identity (B, 45), model_params (B, 204), expression (B, 72))"
        )
    try:
        with torch.no_grad():
            out = module(
                torch.zeros(1, N_IDENTITY),
                torch.zeros(1, N_MODEL_PARAMS),
                torch.zeros(1, N_EXPRESSION),
            )
    except Exception as exc:
        reason = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise InputError(
            f"{path}: forward(identity (1, 45), model_params (1, 204), expression (1, 72)) "
            f"failed: {reason}"
        ) from exc
    ok = (
        isinstance(out, tuple | list)
        and len(out) == 2
        and all(isinstance(o, torch.Tensor) for o in out)
        and out[0].ndim == 3
        and out[0].shape[0] == 1
        and out[0].shape[2] == 3
        and tuple(out[1].shape) == (1, N_JOINTS, SKEL_STATE_WIDTH)
    )
    if not ok:
        got = [tuple(o.shape) if isinstance(o, torch.Tensor) else type(o).__name__
               for o in (out if isinstance(out, tuple | list) else [out])]  # fmt: skip
        raise InputError(
            f"{path}: forward returned {got}; MHR returns (verts (B, V, 3) [cm], "
            f"skel_state (B, {N_JOINTS}, {SKEL_STATE_WIDTH}))"
        )
    return module
