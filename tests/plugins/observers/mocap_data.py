"""Mocap files made from the demo's ground truth, in every layout, for the mocap tests.

The demo's exact frame-wise 3D body (its BODY_KEYPOINTS, nose and hips included) and true
hands are turned from camera axes into a y-up file frame (x, -y, -z: the person faces
+z) and written into each layout's joint order; joints the demo does not have are NaN.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from retarget_framework.types import BODY_KEYPOINTS, FloatArray, Observations
from retarget_plugins.observers.demo import DemoObserver
from retarget_plugins.observers.mocap.layouts import HAND_NAMES, LAYOUTS

CAMERA_TO_FILE = np.diag([1.0, -1.0, -1.0])  # camera axes -> y-up file axes (det +1)


def demo_observations(sequence: str = "thank_you") -> Observations:
    return DemoObserver(sequence=sequence, perception="exact").observe(sequence)


def named_points(obs: Observations) -> dict[str, FloatArray]:
    """Joint name -> (T, 3) positions in the file frame [m]."""
    assert obs.init_body_3d is not None and obs.truth is not None
    points = {name: obs.init_body_3d[:, k] for k, name in enumerate(BODY_KEYPOINTS)}
    for side, names in enumerate(HAND_NAMES):
        for j, name in enumerate(names):
            points[name] = obs.truth.motion.hands[:, side, j]
    return {name: p @ CAMERA_TO_FILE.T for name, p in points.items()}


def layout_joints(obs: Observations, layout: str) -> FloatArray:
    """(T, J, 3) joints of ``layout`` [m, file frame]; NaN where the demo has no such joint."""
    points = named_points(obs)
    T = obs.frames
    return np.stack([points.get(name, np.full((T, 3), np.nan)) for name in LAYOUTS[layout]], axis=1)


# A BVH skeleton over the demo's points: (joint, parent, the demo point it sits at).
BVH_SKELETON: tuple[tuple[str, str | None, str], ...] = (
    ("Hips", None, "hips"),
    ("Spine", "Hips", "spine"),
    ("Neck", "Spine", "neck"),
    ("Head", "Neck", "nose"),
    *(
        item
        for side, s in (("left", "Left"), ("right", "Right"))
        for item in (
            (f"{s}UpLeg", "Hips", f"{side}_hip"),
            (f"{s}Shoulder", "Spine", f"{side}_collar"),
            (f"{s}Arm", f"{s}Shoulder", f"{side}_shoulder"),
            (f"{s}ForeArm", f"{s}Arm", f"{side}_elbow"),
            (f"{s}Hand", f"{s}ForeArm", f"{side}_wrist"),
            *(
                (
                    f"{s}Hand{f.title()}{k}",
                    f"{s}Hand" if k == 1 else f"{s}Hand{f.title()}{k - 1}",
                    f"{side}_{f}{k}" if k < 4 else f"{side}_{f}_tip",
                )
                for f in ("thumb", "index", "middle", "ring", "pinky")
                for k in (1, 2, 3, 4)
            ),
        )
    ),
)


def write_bvh(obs: Observations, path: Path, scale: float = 100.0) -> None:
    """A BVH file (in cm by default) whose joints are at the demo's points: every joint has
    position channels only, its local translation the offset from its parent."""
    points = named_points(obs)
    points["hips"] = 0.5 * (points["left_hip"] + points["right_hip"])
    points["spine"] = 0.5 * (points["hips"] + points["neck"])
    for side in ("left", "right"):
        points[f"{side}_collar"] = 0.5 * (points["neck"] + points[f"{side}_shoulder"])
    where = {name: point for name, _, point in BVH_SKELETON}
    children: dict[str | None, list[str]] = {}
    for name, parent, _ in BVH_SKELETON:
        children.setdefault(parent, []).append(name)
    lines = ["HIERARCHY"]

    def emit(name: str, depth: int) -> None:
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET 0 0 0")
        lines.append(f"{pad}  CHANNELS 3 Xposition Yposition Zposition")
        for child in children.get(name, []):
            emit(child, depth + 1)
        if name not in children:
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET 0 0 1", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    emit("Hips", 0)
    order = [name for name, _, _ in BVH_SKELETON]
    parent_of = {name: parent for name, parent, _ in BVH_SKELETON}
    lines += ["MOTION", f"Frames: {obs.frames}", f"Frame Time: {1.0 / obs.fps:.8f}"]
    for t in range(obs.frames):
        values = []
        for name in _depth_first(children):
            parent = parent_of[name]
            local = points[where[name]][t] - (points[where[parent]][t] if parent else 0.0)
            values += [f"{v:.9f}" for v in scale * local]
        lines.append(" ".join(values))
    assert len(order) == len(_depth_first(children))
    path.write_text("\n".join(lines) + "\n")


def _depth_first(children: dict[str | None, list[str]]) -> list[str]:
    out: list[str] = []

    def walk(name: str) -> None:
        out.append(name)
        for child in children.get(name, []):
            walk(child)

    walk(children[None][0])
    return out
