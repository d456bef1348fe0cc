"""Vectorised forward kinematics and frame Jacobians of the arm chains, over many
configurations at once.

Pinocchio evaluates one configuration per call; retargeting evaluates the same two arm
chains for thousands of frames × candidates. :class:`BatchKinematics` extracts the chains
generically from the Pinocchio model of a :class:`~retarget_framework.robot.RobotKinematics`
and evaluates them in compiled kernels (:func:`chain_row`) over a leading batch axis ``N``:

- every joint on the path from the base to a named frame becomes a node; the arm joints
  (the commands ``A``) are the only moving ones. Every other joint on a path (torso,
  locked joints) sits at its reference value, so its transform is a constant, read once
  from Pinocchio at the reference configuration;
- a moving joint's motion is read from Pinocchio too, not from its type name: the joint
  transform at q = 1 rad is ``exp(S)``, and ``log6`` of it gives the motion axis ``S``.
  Revolute joints of any axis (``RX/RY/RZ``, ``RevoluteUnaligned``) and prismatic ones are
  supported; anything else is rejected naming the joint;
- Jacobians are analytic and world-aligned at the frame origin, like Pinocchio's
  ``LOCAL_WORLD_ALIGNED``: for a revolute joint with world axis a and origin o,
  dp/dq = a × (p − o) and dω/dq = a; for a prismatic one dp/dq = a.

The robot's frame roles (shoulder, elbow, wrist, palm) × sides give ``F = 8`` frames,
indexed ``role_index * H + side``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple, Protocol

import numpy as np

from retarget_framework.errors import RobotDescriptionError
from retarget_framework.jit import jit, jit_inline
from retarget_framework.types import FRAME_ROLES, N_HANDS, FloatArray

MOTION_CHECK_TOLERANCE = 1e-9  # a joint motion must be a pure screw to this accuracy
PROBE_ANGLE_RAD = 1.0  # joint displacement used to read a joint's motion axis [rad]


class ArmChains(Protocol):
    """What the batched kinematics reads of a robot: the attributes of
    :class:`~retarget_framework.robot.RobotKinematics` it uses (a protocol, so this module
    does not import the one that builds it)."""

    @property
    def model(self) -> Any: ...  # pinocchio.Model

    @property
    def q_reference(self) -> FloatArray: ...  # (nq,)

    @property
    def command_names(self) -> Sequence[str]: ...

    @property
    def arm_dof(self) -> int: ...

    @property
    def frame_ids(self) -> Mapping[str, Sequence[int]]: ...  # role -> frame id per side

    @property
    def mimics(self) -> Sequence[Any]: ...  # MimicJoint: .joint, .driver

    @property
    def description(self) -> Any: ...  # RobotDescription: .name


class BatchPoses(NamedTuple):
    """Frame placements (world) for N configurations, and their Jacobians if asked."""

    position: FloatArray  # (N, F, 3) [m]
    rotation: FloatArray  # (N, F, 3, 3)
    jacobian: FloatArray | None  # (N, F, 6, A): linear rows first, world-aligned


class _Node(NamedTuple):
    parent: int  # index into the node list, -1 for the base
    rotation: FloatArray  # (3, 3) constant part: placement (and motion for fixed joints)
    translation: FloatArray  # (3,) in the parent joint frame [m]
    arm_index: int  # column in the arm block (A,), -1 for a constant joint
    revolute: bool
    axis: FloatArray  # (3,) unit motion axis in the joint frame
    axis_hat: FloatArray  # (3, 3) rotation @ [axis]×
    axis_hat2: FloatArray  # (3, 3) rotation @ [axis]×²


def _hat(v: FloatArray) -> FloatArray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def frame_index(role: str, side: int) -> int:
    """Column of ``role`` on ``side`` in the frame axis ``F``."""
    return FRAME_ROLES.index(role) * N_HANDS + side


class BatchKinematics:
    """Batched FK and Jacobians of a robot's named arm frames (see the module docstring).

    Attributes:
        robot: the kinematics it was built from.
        support: (F, A) bool, the arm joints that move each frame.
    """

    def __init__(self, robot: ArmChains) -> None:
        import pinocchio as pin

        self.robot = robot
        model = robot.model
        data = model.createData()
        pin.forwardKinematics(model, data, robot.q_reference)
        arm_joint_ids = [model.getJointId(n) for n in robot.command_names[: robot.arm_dof]]
        arm_of_joint = {jid: a for a, jid in enumerate(arm_joint_ids)}
        frame_ids = [robot.frame_ids[role][side] for role in FRAME_ROLES for side in range(N_HANDS)]
        needed: set[int] = set()
        for fid in frame_ids:
            needed.update(int(j) for j in model.supports[model.frames[fid].parentJoint])
        needed.discard(0)
        driven_by_arm = {
            model.getJointId(m.joint)
            for m in robot.mimics
            if model.getJointId(m.driver) in arm_of_joint
        }
        order = sorted(needed)  # Pinocchio numbers joints parent-first
        node_of_joint: dict[int, int] = {}
        self._nodes: list[_Node] = []
        for jid in order:
            name = model.names[jid]
            if jid in driven_by_arm:
                raise RobotDescriptionError(
                    f"robot {robot.description.name!r}: joint {name!r} mimics an arm joint and "
                    "moves an arm frame; batched kinematics needs independent arm joints"
                )
            parent = node_of_joint.get(int(model.parents[jid]), -1)
            placement = model.jointPlacements[jid]
            arm_index = arm_of_joint.get(jid, -1)
            if arm_index < 0:
                constant = data.liMi[jid]
                node = _Node(
                    parent,
                    np.array(constant.rotation),
                    np.array(constant.translation),
                    -1,
                    False,
                    np.zeros(3),
                    np.zeros((3, 3)),
                    np.zeros((3, 3)),
                )
            else:
                revolute, axis = self._motion_axis(robot, data, jid)
                R = np.array(placement.rotation)
                K = _hat(axis)
                node = _Node(
                    parent,
                    R,
                    np.array(placement.translation),
                    arm_index,
                    revolute,
                    axis,
                    R @ K,
                    R @ K @ K,
                )
            node_of_joint[jid] = len(self._nodes)
            self._nodes.append(node)
        self.support = np.zeros((len(frame_ids), robot.arm_dof), dtype=bool)
        for k, fid in enumerate(frame_ids):
            for jid in model.supports[model.frames[fid].parentJoint]:
                if int(jid) in arm_of_joint:
                    self.support[k, arm_of_joint[int(jid)]] = True
        nodes = self._nodes
        self.chain = Chain(
            node_parent=np.array([n.parent for n in nodes], dtype=np.int64),
            node_rot=np.array([n.rotation for n in nodes]).reshape(-1, 3, 3),
            node_trans=np.array([n.translation for n in nodes]).reshape(-1, 3),
            node_rot_k=np.array([n.axis_hat for n in nodes]).reshape(-1, 3, 3),
            node_rot_k2=np.array([n.axis_hat2 for n in nodes]).reshape(-1, 3, 3),
            node_arm=np.array([n.arm_index for n in nodes], dtype=np.int64),
            node_revolute=np.array([n.revolute for n in nodes], dtype=bool),
            node_axis=np.array([n.axis for n in nodes]).reshape(-1, 3),
            frame_node=np.array(
                [node_of_joint.get(int(model.frames[f].parentJoint), -1) for f in frame_ids],
                dtype=np.int64,
            ),
            frame_rot=np.array([np.array(model.frames[f].placement.rotation) for f in frame_ids]),
            frame_trans=np.array(
                [np.array(model.frames[f].placement.translation) for f in frame_ids]
            ),
            support=self.support,
            arm_node=np.array([node_of_joint.get(j, -1) for j in arm_joint_ids], dtype=np.int64),
        )

    @staticmethod
    def _motion_axis(robot: ArmChains, data: object, jid: int) -> tuple[bool, FloatArray]:
        """(revolute?, unit axis in the joint frame) of a 1-DoF joint, read from Pinocchio."""
        import pinocchio as pin

        model = robot.model
        name = model.names[jid]
        qi = int(model.idx_qs[jid])
        motions = []
        for angle in (0.0, PROBE_ANGLE_RAD):
            q = robot.q_reference.copy()
            q[qi] = angle
            pin.forwardKinematics(model, data, q)
            motions.append(model.jointPlacements[jid].inverse() * data.liMi[jid])  # type: ignore[attr-defined]
        at_zero = motions[0]
        twist = np.asarray(pin.log6(motions[1]).vector) / PROBE_ANGLE_RAD
        v, w = twist[:3], twist[3:]
        identity_at_zero = np.allclose(at_zero.homogeneous, np.eye(4), atol=MOTION_CHECK_TOLERANCE)
        w_norm, v_norm = float(np.linalg.norm(w)), float(np.linalg.norm(v))
        if identity_at_zero and abs(w_norm - 1.0) < MOTION_CHECK_TOLERANCE and v_norm < 1e-9:
            return True, w / w_norm
        if identity_at_zero and w_norm < MOTION_CHECK_TOLERANCE and abs(v_norm - 1.0) < 1e-9:
            return False, v / v_norm
        raise RobotDescriptionError(
            f"robot {robot.description.name!r}: arm joint {name!r} "
            f"({model.joints[jid].shortname()}) is neither a revolute nor a prismatic joint "
            "about a fixed axis; batched kinematics supports those two"
        )

    def poses(
        self, q_arms: FloatArray, jacobians: bool = False, roles: tuple[str, ...] = FRAME_ROLES
    ) -> BatchPoses:
        """World placements of the F frames at arm configurations (N, A), Jacobians if asked.

        ``roles`` limits the Jacobians to those frame roles (the rows of other frames are
        zero): a solver stage that never differentiates the palm does not pay for it.
        """
        q_arms = np.ascontiguousarray(q_arms, dtype=np.float64)
        N, A = q_arms.shape
        F = self.chain.frame_node.size
        position = np.empty((N, F, 3))
        rotation = np.empty((N, F, 3, 3))
        jac = np.zeros((N, F, 6, A)) if jacobians else np.zeros((0, F, 6, A))
        _poses(self.chain, q_arms, self.wanted(roles), jacobians, position, rotation, jac)
        return BatchPoses(position, rotation, jac if jacobians else None)

    @staticmethod
    def wanted(roles: tuple[str, ...]) -> np.ndarray:
        """(F,) bool: the frames of ``roles`` (whose Jacobians a caller needs)."""
        want = np.zeros(len(FRAME_ROLES) * N_HANDS, dtype=bool)
        for role in roles:
            for side in range(N_HANDS):
                want[frame_index(role, side)] = True
        return want


class Chain(NamedTuple):
    """The arm chains as flat arrays, for the compiled kernels (n nodes, F frames, A arms).

    A node's local rotation is ``R + sin θ R K + (1 - cos θ) R K²`` (``node_rot``,
    ``node_rot_k``, ``node_rot_k2``) for a revolute arm joint (Rodrigues about its unit axis,
    K = [axis]×), ``R`` otherwise; its translation is ``t`` (plus ``θ R axis`` for a
    prismatic arm joint). Nodes are parent-first.
    """

    node_parent: np.ndarray  # (n,) int64, -1 for a child of the base
    node_rot: FloatArray  # (n, 3, 3) constant rotation (placement, or motion of a fixed joint)
    node_trans: FloatArray  # (n, 3) translation in the parent joint frame [m]
    node_rot_k: FloatArray  # (n, 3, 3) R [axis]×
    node_rot_k2: FloatArray  # (n, 3, 3) R [axis]×²
    node_arm: np.ndarray  # (n,) int64 arm column, -1 for a constant joint
    node_revolute: np.ndarray  # (n,) bool
    node_axis: FloatArray  # (n, 3) unit motion axis in the joint frame
    frame_node: np.ndarray  # (F,) int64, -1 for a frame on the base
    frame_rot: FloatArray  # (F, 3, 3) frame placement in its joint
    frame_trans: FloatArray  # (F, 3) [m]
    support: np.ndarray  # (F, A) bool: the arm joints that move each frame
    arm_node: np.ndarray  # (A,) int64 node of each arm joint, -1 if it moves no frame


@jit_inline
def chain_row(
    chain: Chain, q: FloatArray, want: np.ndarray, jacobians: bool, work: tuple,
    position: FloatArray, rotation: FloatArray, jac: FloatArray,
) -> None:  # fmt: skip
    """FK of one configuration q (A,): frame positions (F, 3), rotations (F, 3, 3) and, if
    ``jacobians``, the world-aligned Jacobians (F, 6, A) of the ``want`` frames (others are
    left as they are). ``work`` is :func:`chain_work`'s scratch, allocated once by the
    caller. Shared by :meth:`BatchKinematics.poses` and the solvers' compiled objectives."""
    Rw, pw, local, lp = work
    # Element-wise loops only: numba's slice assignment costs far more than a 3×3 loop
    # here (benchmarks/run.py, "Measured").
    for k in range(chain.node_parent.size):
        a = chain.node_arm[k]
        revolute = a >= 0 and chain.node_revolute[k]
        s = math.sin(q[a]) if revolute else 0.0
        c1 = 1.0 - math.cos(q[a]) if revolute else 0.0
        for i in range(3):
            lp[i] = chain.node_trans[k, i]
            for j in range(3):
                local[i, j] = chain.node_rot[k, i, j]
                if revolute:
                    local[i, j] += s * chain.node_rot_k[k, i, j] + c1 * chain.node_rot_k2[k, i, j]
        if a >= 0 and not chain.node_revolute[k]:
            for i in range(3):
                lp[i] += q[a] * (
                    chain.node_rot[k, i, 0] * chain.node_axis[k, 0]
                    + chain.node_rot[k, i, 1] * chain.node_axis[k, 1]
                    + chain.node_rot[k, i, 2] * chain.node_axis[k, 2]
                )
        p = chain.node_parent[k]
        for i in range(3):
            if p < 0:
                pw[k, i] = lp[i]
                for j in range(3):
                    Rw[k, i, j] = local[i, j]
                continue
            pw[k, i] = pw[p, i]
            for j in range(3):
                pw[k, i] += Rw[p, i, j] * lp[j]
                Rw[k, i, j] = (
                    Rw[p, i, 0] * local[0, j] + Rw[p, i, 1] * local[1, j]
                    + Rw[p, i, 2] * local[2, j]
                )  # fmt: skip
    F, A = chain.frame_node.size, q.size
    for f in range(F):
        n = chain.frame_node[f]
        for i in range(3):
            if n < 0:
                position[f, i] = chain.frame_trans[f, i]
                for j in range(3):
                    rotation[f, i, j] = chain.frame_rot[f, i, j]
                continue
            position[f, i] = pw[n, i]
            for j in range(3):
                position[f, i] += Rw[n, i, j] * chain.frame_trans[f, j]
                rotation[f, i, j] = (
                    Rw[n, i, 0] * chain.frame_rot[f, 0, j] + Rw[n, i, 1] * chain.frame_rot[f, 1, j]
                    + Rw[n, i, 2] * chain.frame_rot[f, 2, j]
                )  # fmt: skip
    if not jacobians:
        return
    for f in range(F):
        if not want[f]:
            continue
        for a in range(A):
            if not chain.support[f, a]:
                continue
            n = chain.arm_node[a]
            ax = chain.node_axis[n]
            w0 = Rw[n, 0, 0] * ax[0] + Rw[n, 0, 1] * ax[1] + Rw[n, 0, 2] * ax[2]
            w1 = Rw[n, 1, 0] * ax[0] + Rw[n, 1, 1] * ax[1] + Rw[n, 1, 2] * ax[2]
            w2 = Rw[n, 2, 0] * ax[0] + Rw[n, 2, 1] * ax[1] + Rw[n, 2, 2] * ax[2]
            if chain.node_revolute[n]:
                l0 = position[f, 0] - pw[n, 0]
                l1 = position[f, 1] - pw[n, 1]
                l2 = position[f, 2] - pw[n, 2]
                jac[f, 0, a] = w1 * l2 - w2 * l1
                jac[f, 1, a] = w2 * l0 - w0 * l2
                jac[f, 2, a] = w0 * l1 - w1 * l0
                jac[f, 3, a], jac[f, 4, a], jac[f, 5, a] = w0, w1, w2
            else:
                jac[f, 0, a], jac[f, 1, a], jac[f, 2, a] = w0, w1, w2
                jac[f, 3, a] = jac[f, 4, a] = jac[f, 5, a] = 0.0


@jit
def chain_work(chain: Chain) -> tuple:
    """Scratch of :func:`chain_row`: node rotations (n, 3, 3), positions (n, 3), and one
    local transform."""
    n = chain.node_parent.size
    return np.empty((n, 3, 3)), np.empty((n, 3)), np.empty((3, 3)), np.empty(3)


@jit
def _poses(
    chain: Chain, q: FloatArray, want: np.ndarray, jacobians: bool,
    position: FloatArray, rotation: FloatArray, jac: FloatArray,
) -> None:  # fmt: skip
    """:func:`chain_row` for every row of q (N, A) into (N, ...) outputs."""
    work = chain_work(chain)
    scratch = np.zeros((chain.frame_node.size, 6, q.shape[1]))
    for r in range(q.shape[0]):
        chain_row(
            chain, q[r], want, jacobians, work, position[r], rotation[r],
            jac[r] if jacobians else scratch,
        )  # fmt: skip
