"""The G1 description with the frames the framework needs, derived from ``example-robot-data``.

``example-robot-data`` ships Unitree's ``g1_29dof_with_hand_rev_1_0.urdf`` with
``package://`` mesh URIs and no frames at the joint centres. :func:`derived_urdf` writes,
once per source file into a cache directory, the same URDF plus

- one fixed-joint link per named frame (shoulder, elbow and wrist centres, palm frame),
  placed by :func:`frame_placements` from the kinematic axes (no hand-typed offsets);
- absolute mesh paths (MuJoCo does not resolve ``package://``);
- MuJoCo's ``<mujoco><compiler .../></mujoco>`` block (keep fixed links as bodies);
- the elbow's upper limit at straight (no hyperextension; see :func:`derived_urdf_text`).

Pinocchio, Placo and MuJoCo then load the one derived file, so they agree on every
frame. The cache is keyed by a hash of the source URDF and :data:`DERIVATION_VERSION`,
so a new ``example-robot-data`` or a change here never reuses a stale file.
"""

from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from retarget_framework.errors import RobotDescriptionError
from retarget_framework.io import atomic_write_text, user_cache_dir
from retarget_framework.types import SIDES, FloatArray

DISTRIBUTION = "example-robot-data"
SHARE_DIR = "cmeel.prefix/share"  # where cmeel wheels install a package's data
SOURCE_URDF = "example-robot-data/robots/g1_description/urdf/g1_29dof_with_hand_rev_1_0.urdf"
PACKAGE_PREFIX = "package://"
DERIVATION_VERSION = "2"  # bump when the derived file's content changes
CACHE_ENV = "RETARGET_G1_CACHE"  # overrides the cache directory
DERIVED_NAME = "g1_29dof_with_hand_frames.urdf"

# Links the derived frames ride on. The elbow frame rides on the upper arm and the wrist
# frame on the forearm, *before* the wrist joints: the IK treats arm joints that do not
# move the wrist frame as the distal (palm-orienting) joints.
UPPER_ARM_LINK = "{side}_shoulder_yaw_link"
FOREARM_LINK = "{side}_elbow_link"
PALM_LINK = "{side}_hand_palm_link"
SHOULDER_JOINTS = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw")
ELBOW_JOINT = "elbow"
WRIST_JOINTS = ("wrist_roll", "wrist_pitch")  # their axes meet at the wrist centre
INDEX_BASE_JOINT = "hand_index_0"
MIDDLE_BASE_JOINT = "hand_middle_0"  # the G1 hand's ulnar-most finger


def frame_name(side: str, role: str) -> str:
    """Name of a derived frame link, e.g. ``left_shoulder_centre``, ``right_palm_frame``."""
    return f"{side}_{role}_frame" if role == "palm" else f"{side}_{role}_centre"


@dataclass(frozen=True)
class FramePlacement:
    """A fixed frame on ``parent``: position [m] and rotation of the frame in the link."""

    name: str
    parent: str
    xyz: FloatArray  # (3,)
    rotation: FloatArray  # (3, 3)


def share_dir() -> Path:
    """The directory ``package://`` URIs of ``example-robot-data`` resolve against."""
    try:
        dist = metadata.distribution(DISTRIBUTION)
    except metadata.PackageNotFoundError as exc:
        raise RobotDescriptionError(
            f"robot 'g1' needs the {DISTRIBUTION!r} package (pip install {DISTRIBUTION})"
        ) from exc
    path = Path(str(dist.locate_file(SHARE_DIR)))
    if not (path / SOURCE_URDF).is_file():
        raise RobotDescriptionError(
            f"robot 'g1': {DISTRIBUTION} {dist.version} has no {SOURCE_URDF} under {path}"
        )
    return path


def source_urdf() -> Path:
    return share_dir() / SOURCE_URDF


def _axis_line(model, data, joint: str) -> tuple[FloatArray, FloatArray]:
    """A point on a revolute joint's axis and its unit direction, base frame, at data's q."""
    import pinocchio as pin

    jid = model.getJointId(joint)
    J = pin.getJointJacobian(model, data, jid, pin.ReferenceFrame.WORLD)[:, model.idx_vs[jid]]
    omega = J[3:] / np.linalg.norm(J[3:])
    return np.asarray(data.oMi[jid].translation), omega


def _nearest_in_plane(
    lines: list[tuple[FloatArray, FloatArray]], origin: FloatArray, normal: FloatArray
) -> FloatArray:
    """The point of the plane (origin, normal) nearest, in least squares, to the lines.

    The hinge plane is required: the placo solver (and the bend-direction geometry) need
    the shoulder, elbow and wrist points in the plane perpendicular to the elbow axis.
    """
    e1 = np.cross(normal, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.5:
        e1 = np.cross(normal, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    A, b = [], []
    for point, direction in lines:
        P = np.eye(3) - np.outer(direction, direction)  # distance to the line, squared = |P x|²
        A.append(P @ np.stack([e1, e2], axis=1))
        b.append(P @ (point - origin))
    ab, *_ = np.linalg.lstsq(np.concatenate(A), np.concatenate(b), rcond=None)
    return origin + ab[0] * e1 + ab[1] * e2


def _signed_angle(a: FloatArray, b: FloatArray, axis: FloatArray) -> float:
    """Angle [rad] turning ``a`` onto ``b`` about ``axis`` (both orthogonal to it)."""
    return float(np.arctan2(axis @ np.cross(a, b), a @ b))


def frame_placements(urdf: Path) -> list[FramePlacement]:
    """Shoulder, elbow, wrist and palm frames of both arms, from the URDF's axes at q = 0.

    - elbow: the elbow joint's origin (on the hinge axis), on the upper arm;
    - shoulder: the point of the hinge plane nearest to the three shoulder axes (they do
      not meet on the G1: the pitch and roll axes are 14 mm apart), on the upper arm;
    - wrist: the point of the hinge plane nearest to the roll and pitch axes (they meet
      1.9 mm off the plane), on the forearm;
    - palm: on the palm link, x = the direction the open fingers point, y = index base ->
      middle base (the hand's index -> little direction) made orthogonal to x, z = x × y,
      the human palm frame's convention.
    """
    return _derive(urdf)[0]


def elbow_straight_angles(urdf: Path) -> dict[str, float]:
    """Per side, the elbow angle [rad] at which elbow -> wrist is in line with shoulder
    -> elbow (the frames of :func:`frame_placements`)."""
    return _derive(urdf)[1]


def _derive(urdf: Path) -> tuple[list[FramePlacement], dict[str, float]]:
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(urdf))
    data = model.createData()
    q = pin.neutral(model)
    pin.computeJointJacobians(model, data, q)
    pin.framesForwardKinematics(model, data, q)

    def link_pose(link: str) -> pin.SE3:
        return data.oMf[model.getFrameId(link)]

    placements = []
    straight = {}
    for side in SIDES:
        elbow_point, hinge = _axis_line(model, data, f"{side}_{ELBOW_JOINT}_joint")
        shoulder = _nearest_in_plane(
            [_axis_line(model, data, f"{side}_{j}_joint") for j in SHOULDER_JOINTS],
            elbow_point,
            hinge,
        )
        wrist = _nearest_in_plane(
            [_axis_line(model, data, f"{side}_{j}_joint") for j in WRIST_JOINTS],
            elbow_point,
            hinge,
        )
        straight[side] = _signed_angle(wrist - elbow_point, elbow_point - shoulder, hinge)
        upper = link_pose(UPPER_ARM_LINK.format(side=side))
        fore = link_pose(FOREARM_LINK.format(side=side))
        palm = link_pose(PALM_LINK.format(side=side))
        index = data.oMi[model.getJointId(f"{side}_{INDEX_BASE_JOINT}_joint")].translation
        middle = data.oMi[model.getJointId(f"{side}_{MIDDLE_BASE_JOINT}_joint")].translation
        x = palm.rotation[:, 0]  # finger joints at 0 extend the fingers along the link's x
        y = middle - index
        y = y - (y @ x) * x
        y /= np.linalg.norm(y)
        R_palm = np.stack([x, y, np.cross(x, y)], axis=1)
        for role, link, point, R in (
            ("shoulder", upper, shoulder, upper.rotation),
            ("elbow", upper, elbow_point, upper.rotation),
            ("wrist", fore, wrist, fore.rotation),
            ("palm", palm, palm.translation, R_palm),
        ):
            placements.append(
                FramePlacement(
                    name=frame_name(side, role),
                    parent=model.frames[model.getFrameId(_link_name(side, role))].name,
                    xyz=link.rotation.T @ (np.asarray(point) - link.translation),
                    rotation=link.rotation.T @ R,
                )
            )
    return placements, straight


def _link_name(side: str, role: str) -> str:
    template = {"shoulder": UPPER_ARM_LINK, "elbow": UPPER_ARM_LINK, "wrist": FOREARM_LINK}
    return template.get(role, PALM_LINK).format(side=side)


def _rpy(R: FloatArray) -> FloatArray:
    """URDF roll-pitch-yaw (R = Rz(y) Ry(p) Rx(r)) of a rotation matrix [rad]."""
    import pinocchio as pin

    return np.asarray(pin.rpy.matrixToRpy(R))


def _fmt(values: FloatArray) -> str:
    return " ".join(f"{float(v):.12g}" if abs(v) > 1e-15 else "0" for v in values)


def derived_urdf_text(source: Path, package_root: Path) -> str:
    """The derived URDF: the source plus frame links, absolute meshes, MuJoCo block."""
    try:
        tree = ET.parse(source)
    except (OSError, ET.ParseError) as exc:
        raise RobotDescriptionError(f"robot 'g1': cannot read {source}: {exc}") from exc
    robot = tree.getroot()
    for mesh in robot.iter("mesh"):
        filename = mesh.attrib["filename"]
        if filename.startswith(PACKAGE_PREFIX):
            path = package_root / filename[len(PACKAGE_PREFIX) :]
        else:
            path = (source.parent / filename).resolve()
        mesh.attrib["filename"] = str(path)
    mujoco = ET.Element("mujoco")
    # strippath=false: MuJoCo's URDF import otherwise drops the directories of mesh files.
    # fusestatic=false: the frame links must survive as bodies for MuJoCo's FK.
    ET.SubElement(
        mujoco,
        "compiler",
        strippath="false",
        discardvisual="false",
        fusestatic="false",
        balanceinertia="true",
    )
    robot.insert(0, mujoco)
    placements, straight = _derive(source)
    # The G1's elbow extends 0.68 rad past straight. Beyond straight the bend direction
    # flips, so a hyperextended and a flexed arm with the humerus turned by π give the
    # same segment directions (an ambiguity no human target resolves: a human elbow does
    # not hyperextend). The derived description stops the elbow at straight.
    for joint in robot.iter("joint"):
        for side in SIDES:
            if joint.attrib["name"] == f"{side}_{ELBOW_JOINT}_joint":
                limit = joint.find("limit")
                assert limit is not None
                limit.attrib["upper"] = f"{straight[side]:.12g}"
    for frame in placements:
        ET.SubElement(robot, "link", name=frame.name)
        joint = ET.SubElement(robot, "joint", name=f"{frame.name}_joint", type="fixed")
        ET.SubElement(joint, "parent", link=frame.parent)
        ET.SubElement(joint, "child", link=frame.name)
        ET.SubElement(joint, "origin", xyz=_fmt(frame.xyz), rpy=_fmt(_rpy(frame.rotation)))
    ET.indent(tree)
    header = (
        f"<!-- Derived by retarget_g1.derive (version {DERIVATION_VERSION}) from {source}: "
        "frame links added, mesh paths made absolute, MuJoCo compiler block added. -->\n"
    )
    return header + ET.tostring(robot, encoding="unicode") + "\n"


def cache_dir() -> Path:
    """``$RETARGET_G1_CACHE``, else ``$XDG_CACHE_HOME/retarget_g1``, else ``~/.cache/...``;
    a temporary directory (with a warning) when none of these can be written
    (:func:`retarget_framework.io.user_cache_dir`)."""
    return user_cache_dir("retarget_g1", env=CACHE_ENV)


def derived_urdf() -> Path:
    """Path of the derived URDF, written on first use for this source and version."""
    source = source_urdf()
    digest = hashlib.sha256(source.read_bytes() + DERIVATION_VERSION.encode()).hexdigest()[:16]
    path = cache_dir() / digest / DERIVED_NAME
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, derived_urdf_text(source, share_dir()))
    return path
