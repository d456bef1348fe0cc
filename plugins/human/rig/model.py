"""The rig as a human model (``human=rig``): :class:`RigHumanModel` holds its options and
the per-sequence :class:`~.shape.RigShape`, evaluates the chain of :mod:`.chain` through
the compiled kernels (:mod:`.joint_angles`, :mod:`.kinematics`), and initialises a
sequence by the fit of :mod:`.fit`.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping

import numpy as np
import torch

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.stages.human_model import HumanLandmarks, HumanModel, LandmarksVJP
from retarget_framework.types import BODY_KEYPOINTS, FloatArray, Observations
from retarget_plugins.human import hand_block
from retarget_plugins.human.configs import (
    FIT_POLISH_CHUNK_FRAMES,
    FIT_POLISH_ITERATIONS,
)
from retarget_plugins.human.rig import chain
from retarget_plugins.human.rig.chain import (
    ARM_LIMITS,
    N_ARM,
    ArmChain,
    ChainConstants,
    chain_constants,
    rest_frames,
)
from retarget_plugins.human.rig.fit import Fitter
from retarget_plugins.human.rig.hand_only import hand_only_landmarks
from retarget_plugins.human.rig.joint_angles import JointAngles, JointAnglesFunction
from retarget_plugins.human.rig.kinematics import RigKinematics, RigLandmarksFunction
from retarget_plugins.human.rig.shape import RigShape

_KP = {name: i for i, name in enumerate(BODY_KEYPOINTS)}


@functools.cache
def joint_angle_map() -> JointAngles:
    """The compiled input map for the rig's arm limits and hand layout (one per process)."""
    lo, hi = ARM_LIMITS[:, 0], ARM_LIMITS[:, 1]
    return JointAngles(ARM_LIMITS, hand_block.limit_margin(lo, hi), hand_block.kernel_layout())


_DTYPES = {"float64": torch.float64, "float32": torch.float32}


class RigHumanModel(HumanModel):
    """MHR-named arms and hands over an articulated rig (:mod:`.chain` for frames).

    Inputs of :meth:`forward` (frames first, dtype :attr:`dtype`):

    - ``arms`` (T, 2, 10) or (T, 20) [rad], :data:`~.chain.ARM_DOF_NAMES` per side, left first;
      unconstrained, the effective angles are their soft-limited values;
    - ``hands`` (T, 2, 54) or (T, 108): the continuous blocks of :mod:`.hand_block`;
    - ``root_rotation`` (T, 3, 3): torso axes in camera coordinates (not optimised);
    - ``root_translation`` (T, 3) [m]: the neck in camera coordinates.

    The per-sequence :class:`RigShape` is :attr:`shape`; :meth:`initialise` replaces it
    with the one measured on the sequence.
    """

    def __init__(
        self,
        dtype: str = "float64",
        fit_iterations: int = FIT_POLISH_ITERATIONS,
        shape: RigShape | None = None,
        fit_chunk_frames: int = FIT_POLISH_CHUNK_FRAMES,
    ) -> None:
        if dtype not in _DTYPES:
            raise ConfigError(f"human.dtype={dtype!r} is not one of {sorted(_DTYPES)}")
        if fit_iterations < 0:
            raise ConfigError(f"human.fit_iterations must be >= 0, got {fit_iterations}")
        if (
            isinstance(fit_chunk_frames, bool)
            or not isinstance(fit_chunk_frames, int | float)
            or int(fit_chunk_frames) != fit_chunk_frames
            or fit_chunk_frames < 1
        ):
            raise ConfigError(
                f"human.fit_chunk_frames must be an integer >= 1, got {fit_chunk_frames}"
            )
        self.dtype = _DTYPES[dtype]
        self.fit_iterations = int(fit_iterations)
        self.fit_chunk_frames = int(fit_chunk_frames)
        self._shape = shape if shape is not None else RigShape.default()
        self._cache: dict[torch.dtype, ChainConstants] = {}
        self._kernel: RigKinematics | None = None

    @property
    def shape(self) -> RigShape:
        return self._shape

    @shape.setter
    def shape(self, shape: RigShape) -> None:
        self._shape = shape
        self._cache.clear()
        self._kernel = None

    def state(self) -> dict[str, np.ndarray]:
        """The fitted shape, field by field (float64 arrays)."""
        return {
            f.name: np.asarray(getattr(self._shape, f.name), dtype=np.float64)
            for f in dataclasses.fields(self._shape)
        }

    def with_state(self, state: Mapping[str, np.ndarray]) -> RigHumanModel:
        """A model with the same options and the shape ``state`` holds (:meth:`state`)."""
        if not state:
            return self
        fields = {f.name for f in dataclasses.fields(RigShape)}
        if set(state) != fields:
            raise InputError(
                f"a rig shape has the fields {sorted(fields)}; the motion stores {sorted(state)}"
            )
        copies = {k: np.array(v, dtype=np.float64)[()] for k, v in state.items()}
        return self.with_shape(RigShape(**copies))

    def with_shape(self, shape: RigShape) -> RigHumanModel:
        """A model with the same options and another shape."""
        return RigHumanModel(
            dtype=str(self.dtype).removeprefix("torch."),
            fit_iterations=self.fit_iterations,
            shape=shape,
            fit_chunk_frames=self.fit_chunk_frames,
        )

    def _const(self, dtype: torch.dtype) -> ChainConstants:
        if dtype not in self._cache:
            self._cache[dtype] = chain_constants(self._shape, dtype)
        return self._cache[dtype]

    def parameter_sizes(self) -> dict[str, int]:
        return {"arms": 2 * N_ARM, "hands": 2 * hand_block.N_HAND_BLOCK}

    # -- forward kinematics ------------------------------------------------------------

    def limited_arms(self, arms: torch.Tensor) -> torch.Tensor:
        """(T, 2, 10) effective arm angles [rad] (within :data:`~.chain.ARM_LIMITS`)."""
        c = self._const(arms.dtype)
        return hand_block.soft_limit(arms.reshape(-1, 2, N_ARM), c.arm_lo, c.arm_hi, c.arm_m)

    def joint_angles(self, params: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Effective angles: ``arms`` (T, 2, 10) and ``hand_dofs`` (T, 2, 27) [rad].

        :meth:`limited_arms` and :func:`~.hand_block.decode`, evaluated (with their
        derivatives) by the compiled :class:`~.joint_angles.JointAngles`."""
        arms = params["arms"].reshape(-1, 2, N_ARM)
        hands = params["hands"].reshape(-1, 2, hand_block.N_HAND_BLOCK)
        q, d = JointAnglesFunction.apply(joint_angle_map(), arms, hands)
        return {"arms": q, "hand_dofs": d}

    def arm_chain(self, angles: torch.Tensor) -> ArmChain:
        """Canonical arm FK from effective angles (T, 2, 10) [rad] (:func:`.chain.arm_chain`)."""
        return chain.arm_chain(self._const(angles.dtype), angles)

    def hand_points(self, dofs: torch.Tensor) -> torch.Tensor:
        """(T, 2, 21, 3) canonical-hand-frame landmarks [m] from limited DoFs (T, 2, 27)
        (:func:`.chain.hand_points`)."""
        return chain.hand_points(self._const(dofs.dtype), dofs)

    def landmarks_from_angles(
        self,
        arm_angles: torch.Tensor,
        hand_dofs: torch.Tensor,
        root_rotation: torch.Tensor,
        root_translation: torch.Tensor,
    ) -> HumanLandmarks:
        """Landmarks (camera [m]) from effective angles (T, 2, 10) and DoFs (T, 2, 27).

        Differentiable in every input. Evaluated by the compiled kernel of
        :mod:`.kinematics` (the chain of :meth:`arm_chain` and :meth:`hand_points`,
        with a closed-form backward): the optimisers call this on every step, and as
        torch operations it was per-operation overhead (``benchmarks/rig_kinematics.py``).
        """
        dtype = arm_angles.dtype
        body, hands = RigLandmarksFunction.apply(
            self._kinematics(),
            *(x.to(dtype) for x in (arm_angles, hand_dofs, root_rotation, root_translation)),
        )
        return HumanLandmarks(body=body, hands=hands)

    def _kinematics(self) -> RigKinematics:
        if self._kernel is None:
            self._kernel = RigKinematics(self._shape, rest_frames(self._shape))
        return self._kernel

    def forward(self, params: dict[str, torch.Tensor]) -> HumanLandmarks:
        missing = {"arms", "hands", "root_rotation", "root_translation"} - set(params)
        if missing:
            raise InputError(
                f"rig forward is missing inputs {sorted(missing)}; it takes 'arms' (T, 2, 10), "
                "'hands' (T, 2, 54), 'root_rotation' (T, 3, 3), 'root_translation' (T, 3)"
            )
        angles = self.joint_angles(params)
        return self.landmarks_from_angles(
            angles["arms"], angles["hand_dofs"], params["root_rotation"], params["root_translation"]
        )

    def forward_vjp(
        self, params: Mapping[str, np.ndarray], wrt: tuple[str, ...]
    ) -> tuple[np.ndarray, np.ndarray, LandmarksVJP]:
        """:meth:`forward` and its vector-Jacobian product on arrays, straight through the
        compiled kernels (:class:`~.joint_angles.JointAngles`, then
        :class:`~.kinematics.RigKinematics`), with no torch in between."""
        unknown = set(wrt) - {"arms", "hands"}
        if unknown:
            raise InputError(
                f"rig forward_vjp differentiates 'arms' and 'hands', not {sorted(unknown)}"
            )
        arms, blocks = np.asarray(params["arms"]), np.asarray(params["hands"])
        T = arms.shape[0]
        joint_angles, kinematics = joint_angle_map(), self._kinematics()
        q, d, angle_tape = joint_angles.forward(
            arms.reshape(T, 2, N_ARM), blocks.reshape(T, 2, hand_block.N_HAND_BLOCK)
        )
        R = np.ascontiguousarray(params["root_rotation"], dtype=np.float64)
        t = np.asarray(params["root_translation"], dtype=np.float64)
        body, hands, tape = kinematics.landmarks(q, d, R, t)

        def vjp(g_body: np.ndarray, g_hands: np.ndarray) -> dict[str, np.ndarray]:
            g_q, g_d, _, _ = kinematics.landmarks_vjp(tape, R, g_body, g_hands)
            g_arms, g_blocks = joint_angles.vjp(angle_tape, g_q, g_d)
            grads = {"arms": g_arms.reshape(arms.shape), "hands": g_blocks.reshape(blocks.shape)}
            return {name: grads[name] for name in wrt}

        return body, hands, vjp

    # -- initialisation ----------------------------------------------------------------

    def initialise(self, observations: Observations) -> dict[str, torch.Tensor]:
        """Rig inputs fitted to the frame-wise 3D (:meth:`fit_to_landmarks`), the shape
        measured from it. Hands without a body anywhere (a hand close-up, e.g.
        ``observer=video observer.require_body=false``) start from
        :func:`hand_only_landmarks`: relaxed arms that follow the hand, so that the
        reconstruction holds the arms and fits the hands."""
        obs = observations
        if obs.init_body_3d is None:
            raise InputError(
                f"sequence {obs.sequence!r}: human=rig needs a frame-wise 3D body estimate "
                f"(Observations.init_body_3d), which sources {list(obs.sources)} do not give"
            )
        body, hands = obs.init_body_3d, obs.init_hand_3d
        if not _arm_frames(body, obs.valid).any():
            body, hands = hand_only_landmarks(obs)
        self.shape = RigShape.from_observations(body, hands, obs.valid)
        return self.fit_to_landmarks(body, hands, obs.valid)

    def fit_to_landmarks(
        self,
        body_3d: FloatArray,
        hands_3d: FloatArray | None,
        valid: np.ndarray,
        shape: RigShape | None = None,
    ) -> dict[str, torch.Tensor]:
        """Rig inputs reproducing camera-frame landmarks [m], batched over frames.

        ``body_3d`` (T, K, 3) in :data:`~retarget_framework.types.BODY_KEYPOINTS` layout,
        ``hands_3d`` (T, 2, 21, 3) or ``None``, ``valid`` (T,). Closed form first (torso
        frame from shoulders/hips/neck, clavicle and arm angles from the shoulder -> elbow
        -> wrist geometry, wrist from the palm by Procrustes, finger angles joint by
        joint), then :attr:`fit_iterations` LBFGS steps on the squared landmark error.
        ``shape`` (default :attr:`shape`) must be the shape the result is forwarded with.
        Frames that are invalid or lack shoulders get the neutral pose at the nearest
        valid frame's root; a missing hand gets the neutral hand (all DoFs 0).

        Returns ``arms`` (T, 2, 10), ``hands`` (T, 2, 54), ``root_rotation`` (T, 3, 3),
        ``root_translation`` (T, 3), in :attr:`dtype`.
        """
        model = self if shape is None or shape is self._shape else self.with_shape(shape)
        fitter = Fitter(
            model._const(model.dtype),
            model._kinematics(),
            iterations=model.fit_iterations,
            chunk_frames=model.fit_chunk_frames,
        )
        return fitter.fit(body_3d, hands_3d, valid)

    def __repr__(self) -> str:
        return (
            f"RigHumanModel(dtype={str(self.dtype).removeprefix('torch.')}, "
            f"fit_iterations={self.fit_iterations}, fit_chunk_frames={self.fit_chunk_frames}, "
            f"scale={self._shape.scale:g})"
        )


def _arm_frames(body_3d: FloatArray, valid: np.ndarray) -> np.ndarray:
    """(T,) valid frames with finite shoulders, elbows and wrists on both sides."""
    joints = [_KP[f"{s}_{j}"] for s in ("left", "right") for j in ("shoulder", "elbow", "wrist")]
    return np.asarray(valid, dtype=bool) & np.all(np.isfinite(body_3d[:, joints]), axis=(1, 2))
