"""Vectorised forward kinematics and frame Jacobians of the arm chains, over many
configurations at once.

Pinocchio evaluates one configuration per call; retargeting evaluates the same two arm
chains for thousands of frames × candidates. :class:`BatchKinematics` extracts the chains
generically from the Pinocchio model of a :class:`~retarget_framework.robot.RobotKinematics`
and evaluates them with numpy over a leading batch axis ``N``:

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

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from retarget_framework.errors import RobotDescriptionError
from retarget_framework.types import N_HANDS, FloatArray

if TYPE_CHECKING:
    from retarget_framework.robot import RobotKinematics

FRAME_ROLES = ("shoulder", "elbow", "wrist", "palm")
MOTION_CHECK_TOLERANCE = 1e-9  # a joint motion must be a pure screw to this accuracy
PROBE_ANGLE_RAD = 1.0  # joint displacement used to read a joint's motion axis [rad]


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

    def __init__(self, robot: RobotKinematics) -> None:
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
        self._frame_node = np.array(
            [node_of_joint.get(int(model.frames[f].parentJoint), -1) for f in frame_ids]
        )
        self._frame_rotation = np.array(
            [np.array(model.frames[f].placement.rotation) for f in frame_ids]
        )
        self._frame_translation = np.array(
            [np.array(model.frames[f].placement.translation) for f in frame_ids]
        )
        self.support = np.zeros((len(frame_ids), robot.arm_dof), dtype=bool)
        for k, fid in enumerate(frame_ids):
            for jid in model.supports[model.frames[fid].parentJoint]:
                if int(jid) in arm_of_joint:
                    self.support[k, arm_of_joint[int(jid)]] = True
        self._arm_node = np.array([node_of_joint.get(j, -1) for j in arm_joint_ids])
        self._arm_revolute = np.array(
            [self._nodes[n].revolute if n >= 0 else True for n in self._arm_node]
        )
        self._arm_axis = np.array(
            [self._nodes[n].axis if n >= 0 else np.zeros(3) for n in self._arm_node]
        )
        # Revolute nodes: P, P K, P K² stacked (3, 9), so R(θ) = [1, sin θ, 1 - cos θ] @ basis.
        self._rotation_basis = [
            np.stack([n.rotation, n.axis_hat, n.axis_hat2]).reshape(3, 9) for n in self._nodes
        ]
        # Per frame: the arm columns that move it, and which of them are revolute.
        self._support_columns = [
            (np.flatnonzero(row), self._arm_revolute[np.flatnonzero(row)]) for row in self.support
        ]

    @staticmethod
    def _motion_axis(robot: RobotKinematics, data: object, jid: int) -> tuple[bool, FloatArray]:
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
        q_arms = np.asarray(q_arms, dtype=np.float64)
        N = q_arms.shape[0]
        Rs: list[FloatArray] = []  # (N, 3, 3) per node
        ps: list[FloatArray] = []  # (N, 3) per node
        for node, basis in zip(self._nodes, self._rotation_basis, strict=True):
            if node.arm_index >= 0 and node.revolute:
                # R(θ) = P (I + sin θ K + (1 - cos θ) K²): one (N, 3) × (3, 9) product.
                theta = q_arms[:, node.arm_index]
                coef = np.stack([np.ones(N), np.sin(theta), 1.0 - np.cos(theta)], axis=1)
                local_R = (coef @ basis).reshape(N, 3, 3)
                local_p = None
            else:
                local_R = None
                local_p = None
                if node.arm_index >= 0:
                    theta = q_arms[:, node.arm_index]
                    local_p = node.translation + theta[:, None] * (node.rotation @ node.axis)
            if node.parent < 0:
                Rs.append(
                    np.broadcast_to(node.rotation, (N, 3, 3)).copy() if local_R is None else local_R
                )
                ps.append(
                    np.broadcast_to(node.translation, (N, 3)).copy() if local_p is None else local_p
                )
                continue
            Rp, pp = Rs[node.parent], ps[node.parent]
            Rs.append(_times_constant(Rp, node.rotation) if local_R is None else Rp @ local_R)
            if local_p is None:
                ps.append(pp + (Rp.reshape(-1, 3) @ node.translation).reshape(N, 3))
            else:
                ps.append(pp + np.einsum("nij,nj->ni", Rp, local_p))
        F = self._frame_node.size
        rotation = np.empty((N, F, 3, 3))
        position = np.empty((N, F, 3))
        for k, n in enumerate(self._frame_node):
            if n < 0:
                rotation[:, k] = self._frame_rotation[k]
                position[:, k] = self._frame_translation[k]
            else:
                rotation[:, k] = _times_constant(Rs[n], self._frame_rotation[k])
                position[:, k] = ps[n] + (
                    Rs[n].reshape(-1, 3) @ self._frame_translation[k]
                ).reshape(N, 3)
        if not jacobians:
            return BatchPoses(position, rotation, None)
        A = q_arms.shape[1]
        axis_world = np.zeros((N, A, 3))
        origin = np.zeros((N, A, 3))
        for a, n in enumerate(self._arm_node):
            if n >= 0:
                axis_world[:, a] = (Rs[n].reshape(-1, 3) @ self._arm_axis[a]).reshape(N, 3)
                origin[:, a] = ps[n]
        jac = np.zeros((N, F, 6, A))
        wanted = {frame_index(role, side) for role in roles for side in range(N_HANDS)}
        for k, (cols, revolute) in enumerate(self._support_columns):
            if k not in wanted:
                continue
            axes = axis_world[:, cols]  # (N, c, 3)
            lever = position[:, k, None, :] - origin[:, cols]
            lin = np.empty_like(axes)
            lin[..., 0] = axes[..., 1] * lever[..., 2] - axes[..., 2] * lever[..., 1]
            lin[..., 1] = axes[..., 2] * lever[..., 0] - axes[..., 0] * lever[..., 2]
            lin[..., 2] = axes[..., 0] * lever[..., 1] - axes[..., 1] * lever[..., 0]
            lin[:, ~revolute] = axes[:, ~revolute]
            jac[:, k, :3, cols] = np.moveaxis(lin, 1, 0)
            jac[:, k, 3:, cols[revolute]] = np.moveaxis(axes[:, revolute], 1, 0)
        return BatchPoses(position, rotation, jac)


def _times_constant(R: FloatArray, C: FloatArray) -> FloatArray:
    """R (N, 3, 3) @ C (3, 3) as one BLAS product."""
    return (R.reshape(-1, 3) @ C).reshape(R.shape)
