"""Generate ``haier_s01.urdf``: the one place the Haier S01 geometry and joint limits live.

Run ``python plugins/robots/haier_s01/generate_urdf.py`` after editing a table below and
commit both files; a test checks the committed URDF equals this script's output.

Conventions (robot base frame: x forward, y left, z up). At the zero configuration both
arms hang straight down and every joint frame is aligned with the base frame, so each
axis below is also its direction in the base frame at zero. Joint signs are the usual
humanoid ones: shoulder pitch negative = raising the arm forward, shoulder roll positive
= toward +y (abduction for the left arm, adduction for the right, hence mirrored limits),
elbow positive = flexion (forearm swings forward). The three shoulder axes intersect at
the shoulder centre, the three wrist axes at the wrist centre; the wrist order yaw
(along the forearm), pitch, roll keeps its neutral far from the pitch = ±π/2 singularity.

The hand is mounted like a relaxed human hand: at zero with the arm hanging down the
palm faces the thigh (medial) with the thumb forward. The ``{side}_palm`` frame follows
the human convention: x from the wrist toward the middle finger, y from the index toward
the little finger, z = x × y (palmar for the right hand, dorsal for the left).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

ROBOT_NAME = "haier_s01"
URDF_PATH = Path(__file__).with_name(f"{ROBOT_NAME}.urdf")
SIDES = ("left", "right")
SIDE_SIGN = {"left": 1.0, "right": -1.0}  # +y is the left side

# -- proportions [m] ----------------------------------------------------------------------
SHOULDER_Y = 0.20  # shoulder centre lateral offset (0.40 m between shoulders)
SHOULDER_Z = 0.45  # shoulder centre height above base_link
UPPER_ARM_LENGTH = 0.28  # shoulder centre -> elbow joint
FOREARM_LENGTH = 0.26  # elbow joint -> wrist centre
PALM_OFFSET = 0.04  # wrist centre -> palm frame, along the hand
PALM_LENGTH = 0.10  # wrist centre -> finger base (MCP)
FINGER_PROXIMAL = 0.045
FINGER_DISTAL = 0.035
THUMB_PROXIMAL = 0.04
THUMB_DISTAL = 0.03

ARM_JOINTS = (
    "shoulder_pitch",
    "shoulder_roll",
    "shoulder_yaw",
    "elbow",
    "wrist_yaw",
    "wrist_pitch",
    "wrist_roll",
)
HAND_CHANNELS = ("thumb_rotation", "thumb_bend", "index", "middle", "ring", "little")

# -- the joint limit table [rad], stated once --------------------------------------------
# Arm limits for the left side. The right side mirrors the joints in MIRRORED_ARM_JOINTS
# (right = -reversed(left)); the others have symmetric or sagittal ranges, the same on
# both sides.
ARM_LIMITS_LEFT: dict[str, tuple[float, float]] = {
    "shoulder_pitch": (-3.0, 1.2),  # negative = flexion (raise forward)
    "shoulder_roll": (-0.3, 2.8),  # positive = abduction (outward) on the left
    "shoulder_yaw": (-2.5, 2.5),  # rotation about the upper arm
    "elbow": (0.0, 2.4),  # positive = flexion
    "wrist_yaw": (-2.0, 2.0),  # pronation/supination about the forearm
    "wrist_pitch": (-1.0, 1.0),  # radial/ulnar deviation in the hanging pose
    "wrist_roll": (-1.0, 1.0),  # flexion/extension in the hanging pose
}
MIRRORED_ARM_JOINTS = frozenset({"shoulder_roll"})

# Hand channels: 0 = open/extended, positive = closing. Same on both sides (the joint
# axes are mirrored instead).
HAND_LIMITS: dict[str, tuple[float, float]] = {
    "thumb_rotation": (0.0, 1.3),  # opposition: thumb swings in front of the palm
    "thumb_bend": (0.0, 0.9),
    "index": (0.0, 1.6),
    "middle": (0.0, 1.6),
    "ring": (0.0, 1.6),
    "little": (0.0, 1.6),
}
# Coupled distal joint per finger: name -> (driver channel, multiplier, offset [rad]).
MIMICS: dict[str, tuple[str, float, float]] = {
    "thumb_distal": ("thumb_bend", 1.2, 0.0),
    "index_distal": ("index", 1.1, 0.0),
    "middle_distal": ("middle", 1.1, 0.0),
    "ring_distal": ("ring", 1.1, 0.0),
    "little_distal": ("little", 1.1, 0.0),
}
MIMIC_LIMIT_MARGIN = 0.02  # mimic limits = coupled driver range widened by this [rad]

EFFORT = {"arm": 40.0, "hand": 2.0}  # [N m]
VELOCITY = {"arm": 4.0, "hand": 6.0}  # [rad/s]

# Finger bases across the palm, along the palm frame's -y (index side first) [m].
FINGER_SPREAD = {"index": 0.027, "middle": 0.009, "ring": -0.009, "little": -0.027}


def joint_name(side: str, joint: str) -> str:
    return f"{side}_{joint}_joint"


def arm_joint_names(side: str) -> tuple[str, ...]:
    return tuple(joint_name(side, j) for j in ARM_JOINTS)


def hand_channel_names(side: str) -> tuple[str, ...]:
    return tuple(joint_name(side, c) for c in HAND_CHANNELS)


def arm_limits(side: str) -> dict[str, tuple[float, float]]:
    """Limits [rad] of one arm's joints, by short joint name."""
    if side == "left":
        return dict(ARM_LIMITS_LEFT)
    return {
        j: (-hi, -lo) if j in MIRRORED_ARM_JOINTS else (lo, hi)
        for j, (lo, hi) in ARM_LIMITS_LEFT.items()
    }


def mimic_limits(name: str) -> tuple[float, float]:
    driver, multiplier, offset = MIMICS[name]
    lo, hi = HAND_LIMITS[driver]
    a, b = sorted((multiplier * lo + offset, multiplier * hi + offset))
    return a - MIMIC_LIMIT_MARGIN, b + MIMIC_LIMIT_MARGIN


def collision_links(side: str) -> tuple[str, ...]:
    return (f"{side}_upper_arm_link", f"{side}_forearm_link", f"{side}_hand_link")


# -- XML helpers ---------------------------------------------------------------------------
def _num(x: float) -> str:
    value = round(float(x), 12)
    if value == 0.0:
        value = 0.0  # no "-0"
    return f"{value:.12g}"


def _vec(v: tuple[float, ...] | np.ndarray) -> str:
    return " ".join(_num(x) for x in v)


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw of a rotation matrix (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    pitch = math.asin(-max(-1.0, min(1.0, R[2, 0])))
    if abs(math.cos(pitch)) > 1e-9:
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    else:
        roll = math.atan2(-R[1, 2], R[1, 1])
        yaw = 0.0
    return roll, pitch, yaw


def _origin(parent: ET.Element, xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> None:
    ET.SubElement(parent, "origin", xyz=_vec(xyz), rpy=_vec(rpy))


def _geometry(parent: ET.Element, shape: str, attrs: dict[str, str]) -> None:
    ET.SubElement(ET.SubElement(parent, "geometry"), shape, attrs)


def _add_link(
    robot: ET.Element,
    name: str,
    mass: float,
    com=(0.0, 0.0, 0.0),
    shape: tuple[str, dict[str, str], tuple[float, ...]] | None = None,
    collide: bool = True,
    material: str = "grey",
) -> None:
    """A link with an inertial (solid-shape inertia, or a small sphere when shapeless)."""
    link = ET.SubElement(robot, "link", name=name)
    inertial = ET.SubElement(link, "inertial")
    _origin(inertial, com)
    ET.SubElement(inertial, "mass", value=_num(mass))
    ixx, iyy, izz = _inertia(mass, shape)
    ET.SubElement(
        inertial,
        "inertia",
        ixx=_num(ixx),
        ixy="0",
        ixz="0",
        iyy=_num(iyy),
        iyz="0",
        izz=_num(izz),
    )
    if shape is None:
        return
    kind, attrs, xyz = shape
    tags = ("visual", "collision") if collide else ("visual",)
    for tag in tags:
        element = ET.SubElement(link, tag)
        _origin(element, xyz)
        _geometry(element, kind, attrs)
        if tag == "visual":
            ET.SubElement(element, "material", name=material)


def _inertia(
    mass: float, shape: tuple[str, dict[str, str], tuple[float, ...]] | None
) -> tuple[float, float, float]:
    if shape is None:
        i = 0.4 * mass * 0.01**2  # a 1 cm sphere: keeps MuJoCo's inertia check positive
        return i, i, i
    kind, attrs, _ = shape
    if kind == "box":
        x, y, z = (float(s) for s in attrs["size"].split())
        return (
            mass * (y * y + z * z) / 12,
            mass * (x * x + z * z) / 12,
            mass * (x * x + y * y) / 12,
        )
    r, h = float(attrs["radius"]), float(attrs["length"])  # cylinder along z
    side = mass * (3 * r * r + h * h) / 12
    return side, side, 0.5 * mass * r * r


def _add_joint(
    robot: ET.Element,
    name: str,
    parent: str,
    child: str,
    xyz=(0.0, 0.0, 0.0),
    rpy=(0.0, 0.0, 0.0),
    axis: tuple[float, float, float] | None = None,
    limits: tuple[float, float] | None = None,
    kind: str = "arm",
    mimic: tuple[str, float, float] | None = None,
) -> None:
    joint = ET.SubElement(robot, "joint", name=name, type="fixed" if axis is None else "revolute")
    _origin(joint, xyz, rpy)
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)
    if axis is None or limits is None:
        return
    ET.SubElement(joint, "axis", xyz=_vec(axis))
    ET.SubElement(
        joint,
        "limit",
        lower=_num(limits[0]),
        upper=_num(limits[1]),
        effort=_num(EFFORT[kind]),
        velocity=_num(VELOCITY[kind]),
    )
    if mimic is not None:
        driver, multiplier, offset = mimic
        ET.SubElement(
            joint, "mimic", joint=driver, multiplier=_num(multiplier), offset=_num(offset)
        )


def _add_frame(robot: ET.Element, name: str, parent: str, xyz=(0.0, 0.0, 0.0), rpy=(0, 0, 0)):
    """A named frame: a fixed joint to a tiny massless-ish link."""
    _add_link(robot, name, mass=1e-3)
    _add_joint(robot, f"{name}_frame_joint", parent, name, xyz=xyz, rpy=rpy)


def _cylinder(radius: float, length: float, center_z: float):
    return ("cylinder", {"radius": _num(radius), "length": _num(length)}, (0.0, 0.0, center_z))


# Palm frame in the hand link (aligned with the base at zero): x down the hand, y from the
# index (forward, thumb side) to the little finger (backward), z = x × y.
PALM_ROTATION_IN_HAND = np.column_stack(
    [(0.0, 0.0, -1.0), (-1.0, 0.0, 0.0), np.cross((0.0, 0.0, -1.0), (-1.0, 0.0, 0.0))]
)


def _add_arm(robot: ET.Element, side: str) -> None:
    s = SIDE_SIGN[side]
    limits = arm_limits(side)
    axes = {
        "shoulder_pitch": (0.0, 1.0, 0.0),
        "shoulder_roll": (1.0, 0.0, 0.0),
        "shoulder_yaw": (0.0, 0.0, 1.0),
        "elbow": (0.0, -1.0, 0.0),  # -y so that positive flexion swings the forearm forward
        "wrist_yaw": (0.0, 0.0, 1.0),
        "wrist_pitch": (0.0, 1.0, 0.0),
        "wrist_roll": (1.0, 0.0, 0.0),
    }
    links = {
        "shoulder_pitch": f"{side}_shoulder_pitch_link",
        "shoulder_roll": f"{side}_shoulder_roll_link",
        "shoulder_yaw": f"{side}_upper_arm_link",
        "elbow": f"{side}_forearm_link",
        "wrist_yaw": f"{side}_wrist_yaw_link",
        "wrist_pitch": f"{side}_wrist_pitch_link",
        "wrist_roll": f"{side}_hand_link",
    }
    origins = {
        "shoulder_pitch": (0.0, s * SHOULDER_Y, SHOULDER_Z),
        "elbow": (0.0, 0.0, -UPPER_ARM_LENGTH),
        "wrist_yaw": (0.0, 0.0, -FOREARM_LENGTH),
    }
    shapes = {
        "shoulder_yaw": _cylinder(0.04, UPPER_ARM_LENGTH - 0.04, -UPPER_ARM_LENGTH / 2),
        "elbow": _cylinder(0.035, FOREARM_LENGTH - 0.04, -FOREARM_LENGTH / 2),
        "wrist_roll": (
            "box",
            {"size": _vec((0.08, 0.03, PALM_LENGTH))},
            (0.0, 0.0, -0.01 - PALM_LENGTH / 2),
        ),
    }
    masses = {"shoulder_yaw": 1.6, "elbow": 1.1, "wrist_roll": 0.45}
    parent = "torso"
    for j in ARM_JOINTS:
        shape = shapes.get(j)
        _add_link(
            robot,
            links[j],
            mass=masses.get(j, 0.2),
            com=shape[2] if shape else (0.0, 0.0, 0.0),
            shape=shape,
        )
        _add_joint(
            robot,
            joint_name(side, j),
            parent,
            links[j],
            xyz=origins.get(j, (0.0, 0.0, 0.0)),
            axis=axes[j],
            limits=limits[j],
        )
        parent = links[j]
    _add_frame(robot, f"{side}_shoulder", "torso", xyz=origins["shoulder_pitch"])
    _add_frame(robot, f"{side}_elbow", links["shoulder_yaw"], xyz=origins["elbow"])
    _add_frame(robot, f"{side}_wrist", links["elbow"], xyz=origins["wrist_yaw"])
    _add_frame(
        robot,
        f"{side}_palm",
        links["wrist_roll"],
        xyz=(0.0, 0.0, -PALM_OFFSET),
        rpy=_rpy(PALM_ROTATION_IN_HAND),
    )
    _add_hand(robot, side, links["wrist_roll"])


def _add_hand(robot: ET.Element, side: str, hand_link: str) -> None:
    """Six-channel hand. Axes are mirrored so that a positive channel closes on both sides."""
    palmar_y = -SIDE_SIGN[side]  # the palm faces the body's midline: -y on the left
    flex_axis = (palmar_y, 0.0, 0.0)  # rotates the finger (-z) toward the palmar side
    for finger, x in FINGER_SPREAD.items():
        proximal, distal = f"{side}_{finger}_proximal_link", f"{side}_{finger}_distal_link"
        _add_link(
            robot,
            proximal,
            mass=0.02,
            com=(0.0, 0.0, -FINGER_PROXIMAL / 2),
            shape=_cylinder(0.008, FINGER_PROXIMAL, -FINGER_PROXIMAL / 2),
            collide=False,
        )
        _add_joint(
            robot,
            joint_name(side, finger),
            hand_link,
            proximal,
            xyz=(x, 0.0, -0.01 - PALM_LENGTH),
            axis=flex_axis,
            limits=HAND_LIMITS[finger],
            kind="hand",
        )
        _add_link(
            robot,
            distal,
            mass=0.015,
            com=(0.0, 0.0, -FINGER_DISTAL / 2),
            shape=_cylinder(0.007, FINGER_DISTAL, -FINGER_DISTAL / 2),
            collide=False,
        )
        mimic = f"{finger}_distal"
        _add_joint(
            robot,
            joint_name(side, mimic),
            proximal,
            distal,
            xyz=(0.0, 0.0, -FINGER_PROXIMAL),
            axis=flex_axis,
            limits=mimic_limits(mimic),
            kind="hand",
            mimic=(joint_name(side, MIMICS[mimic][0]), *MIMICS[mimic][1:]),
        )
    # Thumb: its base sits on the palmar side of the radial (forward) edge. Rotation about
    # the hand's long axis swings it from the palm plane to the palmar side (opposition);
    # bend (and its distal mimic) curl it across the palm.
    base = f"{side}_thumb_base_link"
    proximal, distal = f"{side}_thumb_proximal_link", f"{side}_thumb_distal_link"
    direction = np.array([1.0, 0.0, -1.0]) / math.sqrt(2.0)  # radial and down the hand
    thumb_rpy = _rpy(_rotation_z_to(direction))
    _add_link(robot, base, mass=0.03)
    _add_joint(
        robot,
        joint_name(side, "thumb_rotation"),
        hand_link,
        base,
        xyz=(0.03, 0.015 * palmar_y, -0.03),
        axis=(0.0, 0.0, palmar_y),
        limits=HAND_LIMITS["thumb_rotation"],
        kind="hand",
    )
    # Thumb links point along their own -z (like the fingers); the bend axis is the palmar
    # normal, which at rotation 0 swings the thumb toward the little finger.
    _add_link(
        robot,
        proximal,
        mass=0.02,
        com=(0.0, 0.0, -THUMB_PROXIMAL / 2),
        shape=_cylinder(0.009, THUMB_PROXIMAL, -THUMB_PROXIMAL / 2),
        collide=False,
    )
    _add_joint(
        robot,
        joint_name(side, "thumb_bend"),
        base,
        proximal,
        rpy=thumb_rpy,
        axis=(0.0, 1.0, 0.0),  # the frame keeps the hand's y: the palmar normal
        limits=HAND_LIMITS["thumb_bend"],
        kind="hand",
    )
    _add_link(
        robot,
        distal,
        mass=0.015,
        com=(0.0, 0.0, -THUMB_DISTAL / 2),
        shape=_cylinder(0.008, THUMB_DISTAL, -THUMB_DISTAL / 2),
        collide=False,
    )
    _add_joint(
        robot,
        joint_name(side, "thumb_distal"),
        proximal,
        distal,
        xyz=(0.0, 0.0, -THUMB_PROXIMAL),
        axis=(0.0, 1.0, 0.0),
        limits=mimic_limits("thumb_distal"),
        kind="hand",
        mimic=(joint_name(side, "thumb_bend"), *MIMICS["thumb_distal"][1:]),
    )


def _rotation_z_to(direction: np.ndarray) -> np.ndarray:
    """A rotation whose -z axis is ``direction`` (orthogonal to y) and whose y axis is y."""
    z = -direction / np.linalg.norm(direction)
    y = np.array([0.0, 1.0, 0.0])
    x = np.cross(y, z)
    return np.column_stack([x, y, z])


def build_urdf() -> ET.Element:
    robot = ET.Element("robot", name=ROBOT_NAME)
    mujoco = ET.SubElement(robot, "mujoco")
    ET.SubElement(
        mujoco, "compiler", discardvisual="false", fusestatic="false", balanceinertia="true"
    )
    for name, rgba in (("grey", "0.6 0.6 0.65 1"), ("dark", "0.25 0.25 0.3 1")):
        ET.SubElement(ET.SubElement(robot, "material", name=name), "color", rgba=rgba)
    _add_link(robot, "base_link", mass=5.0, com=(0.0, 0.0, 0.0))
    torso_shape = ("box", {"size": _vec((0.20, 0.28, 0.52))}, (0.0, 0.0, 0.26))
    _add_link(robot, "torso", mass=12.0, com=torso_shape[2], shape=torso_shape, material="dark")
    _add_joint(robot, "torso_joint", "base_link", "torso")
    for side in SIDES:
        _add_arm(robot, side)
    return robot


def urdf_text() -> str:
    """The URDF as written to :data:`URDF_PATH` (deterministic)."""
    robot = build_urdf()
    ET.indent(robot, space="  ")
    header = (
        '<?xml version="1.0"?>\n'
        "<!-- Generated by generate_urdf.py; edit the tables there, not this file. -->\n"
    )
    return header + ET.tostring(robot, encoding="unicode") + "\n"


def main() -> None:
    URDF_PATH.write_text(urdf_text())
    print(f"wrote {URDF_PATH}")


if __name__ == "__main__":
    main()
