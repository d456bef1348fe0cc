"""A reader of BVH motion files: the skeleton, the channels, and joint positions by
forward kinematics.

Written for this product rather than taken from a package: the joints' world positions
are all it needs, and a BVH file is two short sections. HIERARCHY declares joints
(``ROOT``/``JOINT``, each with an ``OFFSET`` and ``CHANNELS``) and their ``End Site``
leaves; MOTION gives ``Frames:``, ``Frame Time:`` and one line of channel values per
frame. Rotations are in degrees, composed in the order the channels list them (the BVH
convention: ``Zrotation Xrotation Yrotation`` is ``R = Rz · Rx · Ry``); a joint's
position channels, where present, replace its offset. An ``End Site`` is reported as a
joint named ``<parent>_end`` (fingertips in many skeletons).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from retarget_framework.errors import InputError
from retarget_framework.types import FloatArray

ROTATIONS = ("Xrotation", "Yrotation", "Zrotation")
POSITIONS = ("Xposition", "Yposition", "Zposition")


@dataclass(frozen=True)
class BvhMotion:
    """A BVH file's joints and their world positions, in the file's units and axes."""

    names: tuple[str, ...]  # (J,) joints then End Sites ("<parent>_end"), parents first
    parents: tuple[int, ...]  # (J,) index of each joint's parent, -1 for the root
    positions: FloatArray  # (T, J, 3)
    frame_time_s: float  # [s]


@dataclass
class _Joint:
    name: str
    parent: int
    offset: FloatArray
    channels: tuple[str, ...]


def _axis_rotation(axis: str, angle_rad: FloatArray) -> FloatArray:
    """(T, 3, 3) rotations about ``axis`` ('X', 'Y' or 'Z') by (T,) angles."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    o, z = np.ones_like(c), np.zeros_like(c)
    rows = {
        "X": (o, z, z, z, c, -s, z, s, c),
        "Y": (c, z, s, z, o, z, -s, z, c),
        "Z": (c, -s, z, s, c, z, z, z, o),
    }[axis]
    return np.stack(rows, axis=-1).reshape(*c.shape, 3, 3)


def read_bvh(path: str | Path) -> BvhMotion:
    """Parse a BVH file and compute every joint's position per frame.

    Raises :class:`InputError` naming the file and the line at fault."""
    where = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise InputError(f"{where}: cannot read the BVH file ({e})") from e
    tokens = text.split()
    if not tokens or tokens[0] != "HIERARCHY":
        raise InputError(f"{where}: not a BVH file (it must start with HIERARCHY)")
    joints: list[_Joint] = []
    stack: list[int] = []
    i = 1
    pending: str | None = None

    def number(k: int) -> float:
        try:
            return float(tokens[k])
        except (IndexError, ValueError) as e:
            raise InputError(f"{where}: expected a number, got {tokens[k : k + 1]}") from e

    while i < len(tokens) and tokens[i] != "MOTION":
        tok = tokens[i]
        if tok in ("ROOT", "JOINT"):
            pending = tokens[i + 1]
            i += 2
        elif tok == "End":
            parent = stack[-1] if stack else -1
            pending = f"{joints[parent].name}_end" if parent >= 0 else "end"
            i += 2
        elif tok == "{":
            if pending is None:
                raise InputError(f"{where}: '{{' without a ROOT, JOINT or End Site")
            joints.append(_Joint(pending, stack[-1] if stack else -1, np.zeros(3), ()))
            stack.append(len(joints) - 1)
            pending = None
            i += 1
        elif tok == "}":
            if not stack:
                raise InputError(f"{where}: unbalanced '}}' in HIERARCHY")
            stack.pop()
            i += 1
        elif tok == "OFFSET":
            joints[stack[-1]].offset = np.array([number(i + 1), number(i + 2), number(i + 3)])
            i += 4
        elif tok == "CHANNELS":
            n = int(number(i + 1))
            channels = tuple(tokens[i + 2 : i + 2 + n])
            unknown = set(channels) - set(ROTATIONS) - set(POSITIONS)
            if unknown:
                raise InputError(
                    f"{where}: joint {joints[stack[-1]].name!r} has unknown channels "
                    f"{sorted(unknown)}; valid: {', '.join(POSITIONS + ROTATIONS)}"
                )
            joints[stack[-1]].channels = channels
            i += 2 + n
        else:
            raise InputError(f"{where}: unexpected {tok!r} in HIERARCHY")
    if not joints or stack:
        raise InputError(f"{where}: the HIERARCHY section is empty or unbalanced")
    if tokens[i : i + 2] != ["MOTION", "Frames:"] or tokens[i + 3 : i + 5] != ["Frame", "Time:"]:
        raise InputError(f"{where}: expected 'MOTION', 'Frames: <n>', 'Frame Time: <s>'")
    frames = int(number(i + 2))
    frame_time_s = number(i + 5)
    if frames < 1 or not frame_time_s > 0:
        raise InputError(f"{where}: {frames} frames of {frame_time_s} s; need >= 1 frame, > 0 s")
    n_channels = sum(len(j.channels) for j in joints)
    values = tokens[i + 6 :]
    if len(values) < frames * n_channels:
        raise InputError(
            f"{where}: MOTION holds {len(values)} values, {frames} frames × "
            f"{n_channels} channels need {frames * n_channels}"
        )
    try:
        data = np.asarray(values[: frames * n_channels], dtype=np.float64)
    except ValueError as e:
        raise InputError(f"{where}: MOTION holds a value that is not a number ({e})") from e
    data = data.reshape(frames, n_channels)
    return BvhMotion(
        names=tuple(j.name for j in joints),
        parents=tuple(j.parent for j in joints),
        positions=_forward_kinematics(joints, data),
        frame_time_s=frame_time_s,
    )


def _forward_kinematics(joints: list[_Joint], data: FloatArray) -> FloatArray:
    """(T, J, 3) world positions of every joint from (T, channels) values."""
    T = data.shape[0]
    positions = np.zeros((T, len(joints), 3))
    rotations = np.zeros((T, len(joints), 3, 3))
    column = 0
    for j, joint in enumerate(joints):
        local_t = np.broadcast_to(joint.offset, (T, 3)).copy()
        local_r = np.broadcast_to(np.eye(3), (T, 3, 3)).copy()
        for name in joint.channels:
            value = data[:, column]
            column += 1
            if name in POSITIONS:
                local_t[:, POSITIONS.index(name)] = value
            else:
                local_r = local_r @ _axis_rotation(name[0], np.deg2rad(value))
        if joint.parent < 0:
            positions[:, j] = local_t
            rotations[:, j] = local_r
        else:
            parent_r = rotations[:, joint.parent]
            positions[:, j] = positions[:, joint.parent] + np.einsum(
                "tij,tj->ti", parent_r, local_t
            )
            rotations[:, j] = parent_r @ local_r
    return positions
