"""``rig``: the project's differentiable upper-body + hand rig, parameterised like MHR.

Frames and conventions
----------------------
*Torso frame* (MHR's axes): X = the person's left, Y = up, Z = forward (out of the chest).
``root_rotation`` (T, 3, 3) has the torso axes as columns in camera coordinates (OpenCV:
x right, y down, z forward); a person upright and facing the camera has
``diag(1, -1, -1)`` (:data:`R_FACING_CAMERA`, SAM 3D Body's y/z flip).
``root_translation`` (T, 3) [m] is the torso origin, the neck (base of the neck), in
camera coordinates. Index 0 is the person's left side.

Both sides share one *canonical* chain written for the left side; the right side is its
mirror through the sagittal plane (torso X → −X), so equal parameter values give mirror
poses (MHR's hands share one mean for both sides the same way).

Arm chain per side (``arms`` (T, 2, 10) [rad], :data:`ARM_DOF_NAMES` order, MHR's):

- clavicle ``Rz(rz)·Ry(ry)·Rx(rx)`` about the neck, in torso axes, turns the rest
  neck→shoulder vector: rz > 0 elevates, ry > 0 retracts the shoulder;
- upper arm, rest frame x = down (distal), y = forward, z = medial; XYZ Euler
  (twist, ry, rz): twist > 0 = internal rotation, ry > 0 = abduction (the only gimbal
  lock, ry = ±π/2, is the arm pointing exactly sideways/medially), rz > 0 = flexion
  (forward elevation) — with all zero the arm hangs, palm toward the thigh;
- ``elbow_bend`` about the upper arm's z: > 0 flexes the forearm forward;
- hand = forearm · Rx(lowarm_twist) · Rz(wrist_rz) · Ry(wrist_ry) (SAM 3D Body's local
  wrist XZY order): twist > 0 pronates, wrist_rz > 0 = radial deviation, wrist_ry > 0 =
  extension.

Hand frame (canonical left hand): x distal (wrist → middle MCP), y radial (toward the
thumb), z palmar. Long fingers: MCP ``F·Rz·Ry·Rx`` with rest frame F = (x, palmar,
ulnar), so rz > 0 flexes and ry > 0 deviates radially; PIP, DIP hinges rz > 0 flex.
Thumb: ``thumb0`` (ry, rz) swings wrist → landmark 1 (MHR's thumb0 has no keypoint),
``thumb1`` (3-DoF) at landmark 1, ``thumb2``/``thumb3`` hinges (MCP, IP).

Limits: arm parameters and finger DoFs go through the same smooth saturation
(:func:`~retarget_plugins.human.hand_block.soft_limit`: identity inside the limits minus a
0.1 rad margin, tanh in the margin), so the optimiser works unconstrained and every
effective angle stays within its anatomical range.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
import torch

from retarget_framework import lbfgs
from retarget_framework.errors import ConfigError, InputError
from retarget_framework.geometry import unit
from retarget_framework.stages.human_model import HumanLandmarks, HumanModel, LandmarksVJP
from retarget_framework.temporal import gaussian_smooth_valid
from retarget_framework.types import (
    BODY_KEYPOINTS,
    HAND_INDEX,
    HAND_LITTLE,
    HAND_MIDDLE,
    HAND_RING,
    HAND_THUMB,
    HAND_WRIST,
    N_HAND_LANDMARKS,
    FloatArray,
    Observations,
)
from retarget_plugins.human import hand_block
from retarget_plugins.human.configs import (
    FIT_POLISH_CHUNK_FRAMES,
    FIT_POLISH_ITERATIONS,
)
from retarget_plugins.human.rig_kinematics import (
    FINGER_DOF0,
    THUMB_DOFS,
    JointAngles,
    JointAnglesFunction,
    RigKinematics,
    RigLandmarksFunction,
    soft_limits,
)
from retarget_plugins.human.rig_shape import (
    SIDE_MIRROR,
    THUMB1_FLEXION_DIRECTION,
    THUMB1_REST_DIRECTION,
    RigShape,
    nearest_true,
    torso_frames,
)
from retarget_plugins.human.rotations import (
    axis_angle_to_matrix,
    euler_xyz_to_matrix,
    matrix_to_euler_xyz,
    procrustes_rotation,
    rot_x,
    rot_y,
    rot_z,
    rotation_between,
)
from retarget_plugins.reconstruction.framewise import RELAXED_ARM_BODY

ARM_DOF_NAMES: tuple[str, ...] = (
    "clavicle_rx",
    "clavicle_ry",
    "clavicle_rz",
    "uparm_twist",
    "uparm_ry",
    "uparm_rz",
    "elbow_bend",
    "lowarm_twist",
    "wrist_ry",
    "wrist_rz",
)
N_ARM = len(ARM_DOF_NAMES)
# arms (T, 2, 10) flattened: left side first (index 0 = the person's left).
ARM_PARAMETER_NAMES: tuple[str, ...] = tuple(f"{p}_{n}" for p in ("l", "r") for n in ARM_DOF_NAMES)
# MHR model-parameter indices of arms[:, 0] (left) and arms[:, 1] (right), formats.md §1.3.
ARM_MODEL_INDEX: tuple[tuple[int, ...], tuple[int, ...]] = (
    tuple(range(40, 50)),
    tuple(range(30, 40)),
)
# Per-side hand DoF names (T, 2, 27) in MHR's joint order, e.g. "l_pinky1_rx".
HAND_PARAMETER_NAMES: tuple[str, ...] = tuple(
    f"{p}_{n}" for p in ("l", "r") for n in hand_block.HAND_DOF_NAMES
)

ARM_LIMITS: FloatArray = np.array(
    [
        (-0.35, 0.35),  # clavicle_rx
        (-0.45, 0.45),  # clavicle_ry: protraction (-) / retraction (+)
        (-0.25, 0.60),  # clavicle_rz: depression (-) / elevation (+)
        (-1.50, 1.50),  # uparm_twist: external (-) / internal (+) rotation
        (-0.90, 1.50),  # uparm_ry: adduction across the body (-) / abduction (+)
        (-1.00, 3.00),  # uparm_rz: extension (-) / flexion (+), overhead at ~π
        (-0.10, 2.60),  # elbow_bend: slight hyperextension to ~150° flexion
        (-1.60, 1.60),  # lowarm_twist: supination (-) / pronation (+)
        (-1.20, 1.10),  # wrist_ry: palmar flexion (-) / extension (+)
        (-0.60, 0.40),  # wrist_rz: ulnar (-) / radial (+) deviation
    ]
)  # (10, 2) [rad]

R_FACING_CAMERA: FloatArray = np.diag([1.0, -1.0, -1.0])  # torso axes of an upright person
# facing the camera, in camera coordinates
# Upper-arm rest frame in the (canonical) clavicle frame: columns x down, y forward, z medial.
R_UPARM_REST: FloatArray = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
# Long-finger rest frame in the hand frame: columns x distal, y palmar, z ulnar.
R_FINGER_REST: FloatArray = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

# Long fingers in OpenPose order (index, middle, ring, little) -> first DoF of their MCP
# in the 27-DoF vector (MHR order pinky, ring, middle, index; 5 DoFs per finger).
_FINGER_DOF0 = FINGER_DOF0
_FINGER_LANDMARKS = (HAND_INDEX, HAND_MIDDLE, HAND_RING, HAND_LITTLE)
_THUMB0, _THUMB1, _THUMB2, _THUMB3 = THUMB_DOFS  # DoF offsets of the thumb joints
_KP = {name: i for i, name in enumerate(BODY_KEYPOINTS)}

PLANE_EPS = 1e-9  # below this the flexion plane of a straight finger is undefined
# Clavicle rolls about the neck->shoulder line tried by the closed-form fit [rad].
POLISH_TOLERANCE = 2e-4  # [m] frames whose worst closed-form landmark error is below this
# (squared, summed over the frame) skip the polish
CLAVICLE_ROLL_RANGE = 0.5
CLAVICLE_ROLL_CANDIDATES = 11


def _finite_rows(x: FloatArray) -> np.ndarray:
    return np.all(np.isfinite(x), axis=-1)


class _Constants(NamedTuple):
    """RigShape and the fixed frames as tensors of one dtype (built once per dtype)."""

    arm_lo: torch.Tensor
    arm_hi: torch.Tensor
    arm_m: torch.Tensor
    side: torch.Tensor  # (2, 3) mirror signs
    clavicle: torch.Tensor  # (2, 3) canonical
    upper_arm: torch.Tensor  # (2, 1)
    forearm: torch.Tensor  # (2, 1)
    uparm_rest: torch.Tensor  # (3, 3)
    finger_rest: torch.Tensor  # (3, 3)
    finger_mcp: torch.Tensor  # (2, 4, 3)
    phalanges: torch.Tensor  # (2, 4, 3)
    thumb0_rest: torch.Tensor  # (2, 3, 3)
    thumb_cmc_length: torch.Tensor  # (2, 1)
    thumb01: torch.Tensor  # (2, 3, 3) thumb1 rest frame in the swung thumb0 frame
    thumb_segments: torch.Tensor  # (2, 3)
    scale: float


def _frame(x: FloatArray, toward: FloatArray) -> FloatArray:
    """Rotation with columns x = unit(x), y = toward ⟂ x, z = x × y."""
    x = x / np.linalg.norm(x)
    y = toward - np.dot(toward, x) * x
    y = y / np.linalg.norm(y)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def _rest_frames(shape: RigShape) -> dict[str, FloatArray]:
    """The fixed frames of the chain: mirror signs, rest frames of the upper arm, long
    fingers and thumb (thumb0 (2, 3, 3) from each hand's CMC, thumb1 in it)."""
    thumb0 = np.stack([_frame(c, np.array([0.0, 0.0, 1.0])) for c in shape.thumb_cmc])
    thumb1 = _frame(THUMB1_REST_DIRECTION, THUMB1_FLEXION_DIRECTION)
    return {
        "side": SIDE_MIRROR,
        "uparm_rest": R_UPARM_REST,
        "finger_rest": R_FINGER_REST,
        "thumb0_rest": thumb0,
        "thumb01": np.swapaxes(thumb0, -1, -2) @ thumb1,
    }


def _constants(shape: RigShape, dtype: torch.dtype) -> _Constants:
    def t(a: Any) -> torch.Tensor:
        return torch.as_tensor(np.asarray(a, dtype=np.float64), dtype=dtype)

    lo, hi = t(ARM_LIMITS[:, 0]), t(ARM_LIMITS[:, 1])
    rest = _rest_frames(shape)
    return _Constants(
        arm_lo=lo,
        arm_hi=hi,
        arm_m=hand_block.limit_margin(lo, hi),
        side=t(SIDE_MIRROR),
        clavicle=t(shape.clavicle * SIDE_MIRROR),
        upper_arm=t(shape.upper_arm[:, None]),
        forearm=t(shape.forearm[:, None]),
        uparm_rest=t(R_UPARM_REST),
        finger_rest=t(R_FINGER_REST),
        finger_mcp=t(shape.finger_mcp),
        phalanges=t(shape.finger_phalanges),
        thumb0_rest=t(rest["thumb0_rest"]),
        thumb_cmc_length=t(np.linalg.norm(shape.thumb_cmc, axis=-1)[:, None]),
        thumb01=t(rest["thumb01"]),
        thumb_segments=t(shape.thumb_segments),
        scale=float(shape.scale),
    )


@functools.cache
def _joint_angle_map() -> JointAngles:
    lo, hi = ARM_LIMITS[:, 0], ARM_LIMITS[:, 1]
    return JointAngles(ARM_LIMITS, hand_block.limit_margin(lo, hi), hand_block.kernel_layout())


class ArmChain(NamedTuple):
    """Canonical-side arm forward kinematics (torso axes, neck origin, before mirroring)."""

    shoulder: torch.Tensor  # (T, 2, 3) [m]
    elbow: torch.Tensor  # (T, 2, 3)
    wrist: torch.Tensor  # (T, 2, 3)
    clavicle: torch.Tensor  # (T, 2, 3, 3) clavicle frame
    upper: torch.Tensor  # (T, 2, 3, 3) upper-arm frame (x distal)
    forearm: torch.Tensor  # (T, 2, 3, 3) forearm frame before the twist
    hand: torch.Tensor  # (T, 2, 3, 3) hand frame (x distal, y radial, z palmar)


_DTYPES = {"float64": torch.float64, "float32": torch.float32}


class RigHumanModel(HumanModel):
    """MHR-named arms and hands over an articulated rig (module docstring for frames).

    Inputs of :meth:`forward` (frames first, dtype :attr:`dtype`):

    - ``arms`` (T, 2, 10) or (T, 20) [rad], :data:`ARM_DOF_NAMES` per side, left first;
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
        self._cache: dict[torch.dtype, _Constants] = {}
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

    def _const(self, dtype: torch.dtype) -> _Constants:
        if dtype not in self._cache:
            self._cache[dtype] = _constants(self._shape, dtype)
        return self._cache[dtype]

    def parameter_sizes(self) -> dict[str, int]:
        return {"arms": 2 * N_ARM, "hands": 2 * hand_block.N_HAND_BLOCK}

    # -- forward kinematics ------------------------------------------------------------

    def limited_arms(self, arms: torch.Tensor) -> torch.Tensor:
        """(T, 2, 10) effective arm angles [rad] (within :data:`ARM_LIMITS`)."""
        c = self._const(arms.dtype)
        return hand_block.soft_limit(arms.reshape(-1, 2, N_ARM), c.arm_lo, c.arm_hi, c.arm_m)

    def joint_angles(self, params: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Effective angles: ``arms`` (T, 2, 10) and ``hand_dofs`` (T, 2, 27) [rad].

        :meth:`limited_arms` and :func:`~.hand_block.decode`, evaluated (with their
        derivatives) by the compiled :class:`~.rig_kinematics.JointAngles`."""
        arms = params["arms"].reshape(-1, 2, N_ARM)
        hands = params["hands"].reshape(-1, 2, hand_block.N_HAND_BLOCK)
        q, d = JointAnglesFunction.apply(_joint_angle_map(), arms, hands)
        return {"arms": q, "hand_dofs": d}

    def arm_chain(self, angles: torch.Tensor) -> ArmChain:
        """Canonical arm FK from effective angles (T, 2, 10) [rad]."""
        c = self._const(angles.dtype)
        R_clav = euler_xyz_to_matrix(angles[..., 0:3])
        shoulder = c.scale * (R_clav @ c.clavicle[..., None])[..., 0]
        R_up = R_clav @ c.uparm_rest @ euler_xyz_to_matrix(angles[..., 3:6])
        elbow = shoulder + c.scale * c.upper_arm * R_up[..., :, 0]
        R_fore = R_up @ rot_z(angles[..., 6])
        wrist = elbow + c.scale * c.forearm * R_fore[..., :, 0]
        R_hand = R_fore @ rot_x(angles[..., 7]) @ rot_z(angles[..., 9]) @ rot_y(angles[..., 8])
        return ArmChain(shoulder, elbow, wrist, R_clav, R_up, R_fore, R_hand)

    def hand_points(self, dofs: torch.Tensor) -> torch.Tensor:
        """(T, 2, 21, 3) canonical-hand-frame landmarks [m] from limited DoFs (T, 2, 27)."""
        c = self._const(dofs.dtype)
        lead = dofs.shape[:-1]
        out: list[torch.Tensor | None] = [None] * N_HAND_LANDMARKS
        out[HAND_WRIST] = torch.zeros(*lead, 3, dtype=dofs.dtype)
        # The four long fingers as one batch (T, 2, 4, ...).
        base = torch.as_tensor(_FINGER_DOF0)
        mcp_angles = dofs[..., base[:, None] + torch.arange(3)]  # (T, 2, 4, 3)
        R = c.finger_rest @ euler_xyz_to_matrix(mcp_angles)
        p = c.finger_mcp.expand(*lead, 4, 3)
        points = [p]
        for k in range(3):
            if k > 0:
                R = R @ rot_z(dofs[..., base + 2 + k])
            p = p + c.phalanges[..., k, None] * R[..., :, 0]
            points.append(p)
        for f, ids in enumerate(_FINGER_LANDMARKS):
            for k, i in enumerate(ids):
                out[i] = points[k][..., f, :]
        zero = torch.zeros_like(dofs[..., 0])
        R = c.thumb0_rest @ euler_xyz_to_matrix(
            torch.stack([zero, dofs[..., _THUMB0], dofs[..., _THUMB0 + 1]], dim=-1)
        )
        p = c.thumb_cmc_length * R[..., :, 0]
        out[HAND_THUMB[0]] = p
        R = R @ c.thumb01 @ euler_xyz_to_matrix(dofs[..., _THUMB1 : _THUMB1 + 3])
        for k, i in enumerate(HAND_THUMB[1:]):
            if k > 0:
                R = R @ rot_z(dofs[..., (_THUMB2, _THUMB3)[k - 1]])
            p = p + c.thumb_segments[..., k, None] * R[..., :, 0]
            out[i] = p
        return c.scale * torch.stack(out, dim=-2)  # type: ignore[arg-type]

    def landmarks_from_angles(
        self,
        arm_angles: torch.Tensor,
        hand_dofs: torch.Tensor,
        root_rotation: torch.Tensor,
        root_translation: torch.Tensor,
    ) -> HumanLandmarks:
        """Landmarks (camera [m]) from effective angles (T, 2, 10) and DoFs (T, 2, 27).

        Differentiable in every input. Evaluated by the compiled kernel of
        :mod:`.rig_kinematics` (the chain of :meth:`arm_chain` and :meth:`hand_points`,
        with a closed-form backward): the optimisers call this a hundred times per
        sequence, and as torch operations it was per-operation overhead.
        """
        dtype = arm_angles.dtype
        body, hands = RigLandmarksFunction.apply(
            self._kinematics(),
            *(x.to(dtype) for x in (arm_angles, hand_dofs, root_rotation, root_translation)),
        )
        return HumanLandmarks(body=body, hands=hands)

    def _kinematics(self) -> RigKinematics:
        if self._kernel is None:
            self._kernel = RigKinematics(self._shape, _rest_frames(self._shape))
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
        compiled kernels (:class:`~.rig_kinematics.JointAngles`, then
        :class:`~.rig_kinematics.RigKinematics`), with no torch in between."""
        unknown = set(wrt) - {"arms", "hands"}
        if unknown:
            raise InputError(
                f"rig forward_vjp differentiates 'arms' and 'hands', not {sorted(unknown)}"
            )
        arms, blocks = np.asarray(params["arms"]), np.asarray(params["hands"])
        T = arms.shape[0]
        joint_angles, kinematics = _joint_angle_map(), self._kinematics()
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
        return _Fitter(model).fit(body_3d, hands_3d, valid)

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


# Hand-only input: the arm holding a seen hand reaches toward the camera, its upper arm
# along this direction (camera axes: forward toward the camera and a little down) made
# perpendicular to the forearm.
HAND_ONLY_UPPER_ARM_CAMERA: FloatArray = np.array([0.0, 0.3, -1.0]) / np.hypot(0.3, 1.0)
HAND_ONLY_SMOOTHING_FRAMES = 2.0  # σ of the smoothing of a hand's distal axis [frames]


def hand_only_landmarks(obs: Observations) -> tuple[FloatArray, FloatArray]:
    """Frame-wise body (T, K, 3) and hands (T, 2, 21, 3) [m, camera] for observations with
    hands but no body in any frame (a hand close-up).

    The body is the ``framewise`` reconstruction's relaxed one
    (:data:`~retarget_plugins.reconstruction.framewise.RELAXED_ARM_BODY`, its segment lengths
    too), placed, as there, at the hands' median depth. An arm whose hand is never seen
    hangs relaxed. An arm whose hand is seen holds it where the image shows it: the wrist
    on its 2D wrist's ray, the forearm continuing the hand's distal axis (wrist → middle
    knuckle, smoothed over time), the upper arm reaching toward the camera
    (:data:`HAND_ONLY_UPPER_ARM_CAMERA`, perpendicular to the forearm); the torso follows
    that shoulder (the mean over both arms when both hands are seen). A relaxed hanging
    forearm cannot hold a hand pointing up (the rig's wrist extends by 63° at most): a fit
    of such a hand on it bends every finger to make up the orientation. The depth is one
    per sequence (the median), as one hand's image size gives it poorly frame by frame (a
    false detection reads metres away) and per frame it would shake the arm. A hand's
    depth is its frame-wise 3D wrist's where finite, else the one its size implies: the
    weak-perspective ratio of its pixel offsets from the wrist to its wrist-local 3D
    offsets (camera axes, so a foreshortened hand is measured as such); without 2D hands
    the frame-wise 3D wrist places it. Frames without a hand hold the nearest frame's arm.

    Raises:
        InputError: no hand either, in any frame.
    """
    T = obs.frames
    local = np.full((T, 2, N_HAND_LANDMARKS, 3), np.nan)
    wrist = np.full((T, 2, 3), np.nan)
    if obs.init_hand_3d is not None:
        local = obs.init_hand_3d - obs.init_hand_3d[:, :, :1]
        wrist = obs.init_hand_3d[:, :, 0].copy()
    depth = wrist[..., 2].copy()
    ray = None
    if obs.hand_local_3d is not None:
        conf = np.ones((T, 2)) if obs.hand_local_conf is None else obs.hand_local_conf
        tracked = (conf > 0) & np.all(np.isfinite(obs.hand_local_3d), axis=(2, 3))
        local = np.where(tracked[..., None, None], obs.hand_local_3d, local)
    if obs.hand_2d is not None:
        K = obs.intrinsics
        px = obs.hand_2d
        # Weak perspective: the hand's pixel offsets from its wrist are its wrist-local
        # (camera-axes) offsets times f / depth; their least-squares ratio is the depth
        # (the local 3D's orientation says how foreshortened the hand is).
        offsets_px = (px - px[:, :, :1]) / np.diag(K)[:2]  # (T, 2, 21, 2) at unit depth
        local_xy = local[..., :2]
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.sum(offsets_px * local_xy, axis=(-1, -2)) / np.sum(
                local_xy**2, axis=(-1, -2)
            )
            own = 1.0 / ratio
        depth = np.where(np.isfinite(depth), depth, own)
        ray = np.concatenate([(px[:, :, 0] - K[:2, 2]) / np.diag(K)[:2], np.ones((T, 2, 1))], -1)
    seen = obs.valid[:, None] & np.all(np.isfinite(local), axis=(2, 3))
    seen &= np.isfinite(depth) & (depth > 0)
    seen &= np.all(np.isfinite(wrist if ray is None else ray), axis=-1)
    if not seen.any():
        raise InputError(
            f"sequence {obs.sequence!r}: no frame has shoulders, elbows and wrists in 3D, and "
            f"no hand was seen either (sources {list(obs.sources)}): nothing to retarget"
        )
    if ray is not None:
        wrist = ray * float(np.median(depth[seen]))
    relaxed = np.asarray(RELAXED_ARM_BODY, dtype=np.float64)  # (6, 3) sh L/R, el L/R, wr L/R
    upper = np.linalg.norm(relaxed[2:4] - relaxed[0:2], axis=-1)  # (2,) [m]
    fore = np.linalg.norm(relaxed[4:6] - relaxed[2:4], axis=-1)
    arms = np.broadcast_to(relaxed, (T, 6, 3)).copy()  # relative to the shoulder midpoint
    shifts = np.zeros((T, 2, 3))
    for s in range(2):
        if not seen[:, s].any():
            continue
        rows = nearest_true(seen[:, s])
        distal = np.nan_to_num(
            unit(local[:, s, HAND_MIDDLE[0]] - local[:, s, HAND_WRIST], undefined=np.nan)
        )
        smooth = gaussian_smooth_valid(distal, HAND_ONLY_SMOOTHING_FRAMES, seen[:, s])
        distal = unit(smooth, undefined=np.nan)[rows]
        g = HAND_ONLY_UPPER_ARM_CAMERA
        u = unit(g - np.sum(distal * g, axis=-1, keepdims=True) * distal, undefined=np.nan)
        w = wrist[rows, s]
        elbow = w - fore[s] * distal
        shoulder = elbow - upper[s] * u
        shifts[:, s] = shoulder - relaxed[s]
        arms[:, 2 + s] = elbow - shoulder + relaxed[s]
        arms[:, 4 + s] = w - shoulder + relaxed[s]
    arms_seen = seen.any(axis=0)
    shift = shifts[:, arms_seen].mean(axis=1)  # (T, 3)
    body = np.full((T, len(BODY_KEYPOINTS), 3), np.nan)
    for k, name in enumerate(("shoulder", "elbow", "wrist")):
        for side_i, side in enumerate(("left", "right")):
            body[:, _KP[f"{side}_{name}"]] = arms[:, 2 * k + side_i] + shift
    body[:, _KP["neck"]] = 0.5 * (body[:, _KP["left_shoulder"]] + body[:, _KP["right_shoulder"]])
    wrists = body[:, [_KP["left_wrist"], _KP["right_wrist"]]]
    hands = np.where(seen[..., None, None], local + wrists[:, :, None], np.nan)
    return body, hands


class _Fitter:
    """Closed-form + polish fit of :class:`RigHumanModel` inputs to 3D landmarks."""

    def __init__(self, model: RigHumanModel) -> None:
        self.model = model
        self.dtype = model.dtype
        self.c = model._const(model.dtype)

    def t(self, a: Any) -> torch.Tensor:
        return torch.as_tensor(np.asarray(a, dtype=np.float64), dtype=self.dtype)

    def fit(
        self, body_3d: FloatArray, hands_3d: FloatArray | None, valid: np.ndarray
    ) -> dict[str, torch.Tensor]:
        body = np.asarray(body_3d, dtype=np.float64)
        T = body.shape[0]
        if body.shape != (T, len(BODY_KEYPOINTS), 3):
            raise InputError(
                f"body_3d has shape {body.shape}, expected (T, {len(BODY_KEYPOINTS)}, 3)"
            )
        if hands_3d is not None and np.shape(hands_3d) != (T, 2, N_HAND_LANDMARKS, 3):
            raise InputError(f"hands_3d has shape {np.shape(hands_3d)}, expected ({T}, 2, 21, 3)")
        R_np, origin_np = torso_frames(body)
        arm_pts = np.stack(
            [
                np.stack([body[:, _KP[f"{s}_{j}"]] for s in ("left", "right")], axis=1)
                for j in ("shoulder", "elbow", "wrist")
            ],
            axis=2,
        )  # (T, 2, 3 joints, 3)
        ok = (
            np.asarray(valid, dtype=bool)
            & _finite_rows(origin_np)
            & np.all(np.isfinite(R_np), axis=(1, 2))
            & np.all(np.isfinite(arm_pts), axis=(1, 2, 3))
        )
        if not ok.any():
            raise InputError(
                "fit_to_landmarks: no valid frame has finite shoulders, elbows and wrists"
            )
        # Frames without a usable body hold the nearest usable frame's root.
        nearest = nearest_true(ok)
        R_root = self.t(R_np[nearest])
        t_root = self.t(origin_np[nearest])
        arm_obs = self.t(np.where(ok[:, None, None, None], arm_pts, arm_pts[nearest]))
        if hands_3d is not None:
            hand_np = np.asarray(hands_3d, dtype=np.float64)
            hand_ok = ok[:, None] & np.all(np.isfinite(hand_np), axis=(2, 3))
            hand_obs = self.t(np.where(hand_ok[..., None, None], hand_np, 0.0))
        else:
            hand_ok = np.zeros((T, 2), dtype=bool)
            hand_obs = torch.zeros(T, 2, N_HAND_LANDMARKS, 3, dtype=self.dtype)
        hand_mask = self.t(hand_ok)
        # Observations into canonical torso coordinates (neck origin, left-side chain).
        side = self.c.side
        arm_can = ((arm_obs - t_root[:, None, None]) @ R_root[:, None]) * side[:, None, :]
        hand_can = ((hand_obs - t_root[:, None, None]) @ R_root[:, None]) * side[:, None, :]
        with torch.no_grad():
            arms = self._arm_angles(arm_can, hand_can, hand_mask)
            chain = self.model.arm_chain(
                hand_block.soft_limit(arms, self.c.arm_lo, self.c.arm_hi, self.c.arm_m)
            )
            local = (hand_can - hand_can[..., :1, :]) @ chain.hand / self.c.scale
            dofs = torch.where(hand_mask[..., None] > 0, self._finger_angles(local), 0.0)
        arms_raw, dof_raw = self._polish(
            arms, hand_block.unlimit_dofs(dofs), R_root, t_root, arm_obs, hand_obs,
            self.t(ok), hand_mask,
        )  # fmt: skip
        arms_out = hand_block.soft_limit_inverse(
            hand_block.soft_limit(arms_raw, self.c.arm_lo, self.c.arm_hi, self.c.arm_m),
            self.c.arm_lo,
            self.c.arm_hi,
            self.c.arm_m,
        )
        return {
            "arms": arms_out,
            "hands": hand_block.encode(hand_block.limit_dofs(dof_raw)),
            "root_rotation": R_root,
            "root_translation": t_root,
        }

    def _unlimit_arms(self, angles: torch.Tensor) -> torch.Tensor:
        return hand_block.soft_limit_inverse(angles, self.c.arm_lo, self.c.arm_hi, self.c.arm_m)

    def _arm_angles(
        self, arm: torch.Tensor, hand: torch.Tensor, hand_mask: torch.Tensor
    ) -> torch.Tensor:
        """Raw arm parameters (T, 2, 10) from canonical shoulder/elbow/wrist (T, 2, 3, 3).

        The closed form leaves two choices per arm: the clavicle's roll about the
        neck→shoulder line (the landmarks fix only the shoulder's direction; the roll tilts
        the upper arm's parent frame, trading clavicle rx against shoulder flexion) and the
        (twist, bend) vs (twist ± π, −bend) branch of a nearly straight elbow. Every
        combination of :data:`CLAVICLE_ROLL_CANDIDATES` rolls and both branches is solved
        at once, and each arm keeps the one whose limited pose best reproduces its
        shoulder, elbow, wrist and palm.
        """
        c = self.c
        rolls = torch.linspace(-CLAVICLE_ROLL_RANGE, CLAVICLE_ROLL_RANGE, CLAVICLE_ROLL_CANDIDATES)
        roll = torch.cat([rolls, rolls]).to(self.dtype)[:, None, None]  # (C, 1, 1)
        flip = torch.cat([torch.zeros_like(rolls), torch.ones_like(rolls)]).bool()[:, None, None]
        palm = self._palm_rotation(hand)
        cand = self._arm_branch(arm, palm, hand_mask, roll, flip)  # (C, T, 2, 10) raw
        chain = self.model.arm_chain(hand_block.soft_limit(cand, c.arm_lo, c.arm_hi, c.arm_m))
        err = sum(
            ((p - arm[..., k, :]) ** 2).sum(-1)
            for k, p in enumerate((chain.shoulder, chain.elbow, chain.wrist))
        )
        mcp_rest = c.finger_mcp * c.scale  # (2, 4, 3) hand frame
        palm_pts = mcp_rest @ chain.hand.transpose(-1, -2) + chain.wrist[..., None, :]
        ids = [f[0] for f in _FINGER_LANDMARKS]
        palm_err = ((palm_pts - hand[..., ids, :]) ** 2).sum(-1).sum(-1)
        err = err + torch.where(hand_mask > 0, palm_err, 0.0)
        # Prefer the unrolled, positive-bend candidate on ties (straight arms, no hand).
        prior = 1e-9 * (roll.abs() + flip)
        best = (err + prior).argmin(dim=0)  # (T, 2)
        return torch.take_along_dim(cand, best[None, ..., None], dim=0)[0]

    def _arm_branch(
        self,
        arm: torch.Tensor,
        palm: torch.Tensor,
        hand_mask: torch.Tensor,
        roll: torch.Tensor,
        flip: torch.Tensor,
    ) -> torch.Tensor:
        """One closed-form branch (raw (C, T, 2, 10)) per clavicle roll and elbow branch."""
        c = self.c
        sh, el, wr = arm[..., 0, :], arm[..., 1, :], arm[..., 2, :]
        # Clavicle: the minimal rotation onto the observed shoulder, then a roll about it.
        s_dir = sh / torch.linalg.vector_norm(sh, dim=-1, keepdim=True).clamp_min(1e-12)
        R_min = rotation_between(c.clavicle.expand_as(sh), sh)
        R_roll = axis_angle_to_matrix(s_dir * roll[..., None])
        clav = self._clip(matrix_to_euler_xyz(R_roll @ R_min), 0, 3)
        R_clav = euler_xyz_to_matrix(clav)
        # Upper arm: swing (ry, rz) from its direction, twist from the elbow's bend plane.
        base = R_clav @ c.uparm_rest
        u = (base.transpose(-1, -2) @ (el - sh)[..., None])[..., 0]
        u = u / torch.linalg.vector_norm(u, dim=-1, keepdim=True).clamp_min(1e-12)
        ry = torch.asin((-u[..., 2]).clamp(-1.0, 1.0))
        rz = torch.atan2(u[..., 1], u[..., 0])
        R_swing = base @ euler_xyz_to_matrix(torch.stack([torch.zeros_like(ry), ry, rz], -1))
        g = (R_swing.transpose(-1, -2) @ (wr - el)[..., None])[..., 0]
        twist = torch.atan2(g[..., 2], g[..., 1])
        bend = torch.atan2(torch.sqrt(g[..., 1] ** 2 + g[..., 2] ** 2), g[..., 0])
        twist = torch.where(flip, twist - torch.pi * torch.sign(twist), twist)
        bend = torch.where(flip, -bend, bend)
        up = self._clip(torch.stack([twist, ry, rz], -1), 3, 6)
        R_up = base @ euler_xyz_to_matrix(up)
        bend = self._clip(bend[..., None], 6, 7)[..., 0]
        R_fore = R_up @ rot_z(bend)
        # Forearm twist and wrist: R_fore^T R_hand = Rx(a) Rz(b) Ry(c), hand from the palm.
        A = R_fore.transpose(-1, -2) @ palm
        a = torch.atan2(A[..., 2, 1], A[..., 1, 1])
        b = torch.asin((-A[..., 0, 1]).clamp(-1.0, 1.0))
        cc = torch.atan2(A[..., 0, 2], A[..., 0, 0])
        wrist = torch.stack([a, cc, b], -1)  # (twist, ry, rz); neutral without a hand
        wrist = torch.where(hand_mask[..., None] > 0, wrist, 0.0)
        wrist = self._clip(wrist, 7, 10)
        clav, up, bend = (
            torch.broadcast_to(v, wrist.shape[:-1] + v.shape[-1:])
            for v in (clav, up, bend[..., None])
        )
        return self._unlimit_arms(torch.cat([clav, up, bend, wrist], dim=-1))

    def _clip(self, angles: torch.Tensor, start: int, stop: int) -> torch.Tensor:
        """Clamp a slice of desired arm angles to their limits (what the arm can reach), so
        later joints are solved from the reached pose; inside the limits the soft limit's
        inverse then reproduces them exactly."""
        s = slice(start, stop)
        return torch.minimum(torch.maximum(angles, self.c.arm_lo[s]), self.c.arm_hi[s])

    def _palm_rotation(self, hand: torch.Tensor) -> torch.Tensor:
        """(T, 2, 3, 3) hand frames from the palm points (wrist and 4 MCPs), by Procrustes."""
        c = self.c
        src = torch.cat([torch.zeros_like(c.finger_mcp[:, :1]), c.finger_mcp], dim=1) * c.scale
        ids = [HAND_WRIST, *(f[0] for f in _FINGER_LANDMARKS)]
        dst = hand[..., ids, :] - hand[..., :1, :]
        src_c = src - src.mean(dim=1, keepdim=True)
        dst_c = dst - dst.mean(dim=2, keepdim=True)
        return procrustes_rotation(src_c.expand_as(dst_c), dst_c)

    def _finger_angles(self, local: torch.Tensor) -> torch.Tensor:
        """Limited DoFs (T, 2, 27) from canonical-hand-frame landmarks (T, 2, 21, 3) [m]."""
        c = self.c
        lo, hi = (self.t(hand_block.HAND_DOF_LIMITS[:, i]) for i in (0, 1))

        def lim(x: torch.Tensor, i: int) -> torch.Tensor:
            return x.clamp(float(lo[i]), float(hi[i]))  # the reached angle (see _clip)

        dofs: list[torch.Tensor | None] = [None] * hand_block.N_HAND_DOFS
        for f, ids in enumerate(_FINGER_LANDMARKS):
            d0 = _FINGER_DOF0[f]
            P = local[..., list(ids), :]  # (T, 2, 4, 3): MCP, PIP, DIP, tip
            rest = c.finger_rest.expand(*P.shape[:2], 3, 3)
            angles = self._chain_angles(rest, P, lim, (d0, d0 + 1, d0 + 2, d0 + 3, d0 + 4))
            for i, v in angles.items():
                dofs[i] = v
        # Thumb0 swings wrist -> landmark 1; the rest of the thumb like a finger.
        P = local[..., [HAND_WRIST, *HAND_THUMB], :]  # (T, 2, 5, 3)
        rest0 = c.thumb0_rest.expand(*P.shape[:2], 3, 3)
        ry0, rz0 = _swing(rest0, P[..., 1, :] - P[..., 0, :])
        ry0, rz0 = lim(ry0, _THUMB0), lim(rz0, _THUMB0 + 1)
        dofs[_THUMB0], dofs[_THUMB0 + 1] = ry0, rz0
        zero = torch.zeros_like(ry0)
        R0 = rest0 @ euler_xyz_to_matrix(torch.stack([zero, ry0, rz0], -1)) @ c.thumb01
        thumb_ids = (_THUMB1, _THUMB1 + 1, _THUMB1 + 2, _THUMB2, _THUMB3)
        for i, v in self._chain_angles(R0, P[..., 1:, :], lim, thumb_ids).items():
            dofs[i] = v
        return torch.stack(dofs, dim=-1)  # type: ignore[arg-type]

    @staticmethod
    def _chain_angles(
        rest: torch.Tensor, P: torch.Tensor, lim: Any, ids: tuple[int, int, int, int, int]
    ) -> dict[int, torch.Tensor]:
        """A 3-DoF joint then two hinges from 4 points (base, joint 2, joint 3, tip).

        The swing (ry, rz) points the first bone; the twist rx puts the hinges' common
        plane (both hinges turn about the same local z) through the two distal bones,
        taking whichever is further from the first bone's line; with |rx| < π/2 the
        hinge angles keep their sign (hyperextension stays negative).
        """
        ry, rz = _swing(rest, P[..., 1, :] - P[..., 0, :])
        ry, rz = lim(ry, ids[1]), lim(rz, ids[2])
        zero = torch.zeros_like(ry)
        R_swing = rest @ euler_xyz_to_matrix(torch.stack([zero, ry, rz], -1))
        g2 = (R_swing.transpose(-1, -2) @ (P[..., 2, :] - P[..., 1, :])[..., None])[..., 0]
        g3 = (R_swing.transpose(-1, -2) @ (P[..., 3, :] - P[..., 2, :])[..., None])[..., 0]
        off2 = g2[..., 1] ** 2 + g2[..., 2] ** 2
        off3 = g3[..., 1] ** 2 + g3[..., 2] ** 2
        g = torch.where((off2 >= off3)[..., None], g2, g3)
        gy = torch.where(g[..., 1] >= 0, g[..., 1], -g[..., 1])
        gz = torch.where(g[..., 1] >= 0, g[..., 2], -g[..., 2])
        rx = torch.where(torch.maximum(off2, off3) > PLANE_EPS, torch.atan2(gz, gy), zero)
        rx = lim(rx, ids[0])
        R = R_swing @ rot_x(rx)
        out = {ids[0]: rx, ids[1]: ry, ids[2]: rz}
        for k, i in ((2, ids[3]), (3, ids[4])):
            v = (R.transpose(-1, -2) @ (P[..., k, :] - P[..., k - 1, :])[..., None])[..., 0]
            angle = lim(torch.atan2(v[..., 1], v[..., 0]), i)
            out[i] = angle
            R = R @ rot_z(angle)
        return out

    def _polish(
        self,
        arms: torch.Tensor,
        dofs_raw: torch.Tensor,
        R_root: torch.Tensor,
        t_root: torch.Tensor,
        arm_obs: torch.Tensor,
        hand_obs: torch.Tensor,
        frame_ok: torch.Tensor,
        hand_mask: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """LBFGS on the squared landmark error of the frames the closed form leaves more
        than :data:`POLISH_TOLERANCE` off (noise, limits). The frames' problems are
        independent, so one LBFGS over the sum of a chunk of them (at most
        ``fit_chunk_frames``) is a batched per-frame solve; each frame keeps the polished
        values only if they lower its own error."""
        c = self.c
        kinematics = self.model._kinematics()
        arm_limits = tuple(v.numpy() for v in (c.arm_lo, c.arm_hi, c.arm_m))
        dof_limits = tuple(v.numpy() for v in hand_block._limit_tensors(dofs_raw))

        def f64(x: torch.Tensor) -> np.ndarray:
            return np.ascontiguousarray(x.detach().numpy(), dtype=np.float64)

        body_obs = f64(arm_obs.transpose(1, 2).reshape(-1, 6, 3))  # BODY_LANDMARKS rows 1..6
        hands_obs, R, t = f64(hand_obs), f64(R_root), f64(t_root)
        ok, mask = f64(frame_ok), f64(hand_mask)

        def observed(sel: np.ndarray) -> tuple[np.ndarray, ...]:
            """The frames ``sel`` of the observations, gathered once per problem."""
            return R[sel], t[sel], body_obs[sel], hands_obs[sel], ok[sel, None], mask[sel, :, None]

        def frame_errors(
            a: np.ndarray, d: np.ndarray, obs: tuple[np.ndarray, ...], gradient: bool = False
        ) -> tuple[np.ndarray, np.ndarray | None]:
            """(n,) squared error [mm²] summed over each frame's landmarks (``obs`` from
            :func:`observed`) and, if asked, the gradient of their mean w.r.t. (a, d)
            flattened."""
            R_sel, t_sel, body_sel, hands_sel, w_body, w_hand = obs
            q, dq = soft_limits(a, *arm_limits)
            dofs, ddofs = soft_limits(d, *dof_limits)
            body, hands, tape = kinematics.landmarks(q, dofs, R_sel, t_sel)
            r_body, r_hand = body[:, 1:] - body_sel, hands - hands_sel
            errors = 1e6 * (
                ((r_body**2).sum(-1) * w_body).sum(-1) + ((r_hand**2).sum(-1) * w_hand).sum((1, 2))
            )
            if not gradient:
                return errors, None
            n = a.shape[0]
            g_body = np.zeros_like(body)
            g_body[:, 1:] = 2e6 / n * r_body * w_body[..., None]
            g_hands = 2e6 / n * r_hand * w_hand[..., None]
            g_q, g_d, _, _ = kinematics.landmarks_vjp(tape, R_sel, g_body, g_hands)
            return errors, np.concatenate([(g_q * dq).ravel(), (g_d * ddofs).ravel()])

        a_all, d_all = f64(arms), f64(dofs_raw)
        worst, _ = frame_errors(a_all, d_all, observed(np.arange(a_all.shape[0])))
        sel = np.flatnonzero(worst > (1e3 * POLISH_TOLERANCE) ** 2)
        if self.model.fit_iterations == 0 or sel.size == 0:
            return arms, dofs_raw
        x_arms, x_dofs = a_all[sel], d_all[sel]
        chunk = self.model.fit_chunk_frames
        for start in range(0, sel.size, chunk):
            rows = slice(start, min(start + chunk, sel.size))
            obs = observed(sel[rows])
            a_shape, d_shape = x_arms[rows].shape, x_dofs[rows].shape
            n_arms = x_arms[rows].size

            def objective(
                x: np.ndarray,
                obs: tuple[np.ndarray, ...] = obs,
                shapes: tuple[tuple[int, ...], ...] = (a_shape, d_shape),
                n_arms: int = n_arms,
            ) -> tuple[float, np.ndarray]:
                a, d = x[:n_arms].reshape(shapes[0]), x[n_arms:].reshape(shapes[1])
                errors, grad = frame_errors(a, d, obs, True)
                assert grad is not None
                return float(errors.mean()), grad

            # torch.optim.LBFGS's defaults (history 100, max_eval = 1.25 max_iter), on numpy.
            result = lbfgs.minimize(
                objective,
                np.concatenate([x_arms[rows].ravel(), x_dofs[rows].ravel()]),
                max_iter=self.model.fit_iterations,
                tolerance_grad=1e-9,
                tolerance_change=1e-12,
            )
            x_arms[rows] = result.x[:n_arms].reshape(a_shape)
            x_dofs[rows] = result.x[n_arms:].reshape(d_shape)
        better = frame_errors(x_arms, x_dofs, observed(sel))[0] < worst[sel]
        arms, dofs_raw = arms.clone(), dofs_raw.clone()
        keep = torch.as_tensor(sel[better])
        arms[keep] = torch.as_tensor(x_arms[better], dtype=arms.dtype)
        dofs_raw[keep] = torch.as_tensor(x_dofs[better], dtype=dofs_raw.dtype)
        return arms, dofs_raw


def _swing(rest: torch.Tensor, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(ry, rz) with ``rest · Rz(rz) · Ry(ry) · x̂`` along ``v`` (..., 3)."""
    u = (rest.transpose(-1, -2) @ v[..., None])[..., 0]
    u = u / torch.linalg.vector_norm(u, dim=-1, keepdim=True).clamp_min(1e-12)
    return torch.asin((-u[..., 2]).clamp(-1.0, 1.0)), torch.atan2(u[..., 1], u[..., 0])
