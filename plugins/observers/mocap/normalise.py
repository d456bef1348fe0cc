"""Units, up axis and facing: a motion file's landmarks into the *person frame*, with
the checks that the joint map fits the data.

The person frame has robot-aligned axes (x forward: where the person faces, y to the
person's left, z up), metres, and its origin at the mean shoulder midpoint. The facing
is inferred from the body: the horizontal normal of the shoulder line (the hips' where
the layout has no shoulders), averaged over the sequence. The checks catch the usual
mistakes in a file's description: wrong units (implausible bone lengths), a wrong up
axis (a spine that does not point up), and left and right swapped (the face or the toes
behind the shoulder line: a mirrored or wrongly labelled skeleton).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from retarget_framework.errors import ConfigError, InputError, choices
from retarget_framework.geometry import unit
from retarget_framework.types import BODY_KEYPOINTS, FloatArray
from retarget_plugins.observers.mocap.layouts import Landmarks

UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001}  # [m per file unit]
UP_AXES: tuple[str, ...] = ("x", "y", "z", "-x", "-y", "-z")
# Plausible adult segment lengths [m] (medians over the sequence): wide bounds, meant to
# catch a wrong unit (a factor of 10 or more) or a wrong joint map, not to judge bodies.
BONE_RANGES_M: dict[str, tuple[float, float]] = {
    "shoulder width": (0.15, 0.70),
    "upper arm": (0.12, 0.55),
    "forearm": (0.10, 0.50),
}
MAX_SPINE_TILT_DEG = 60.0  # a spine (hips -> neck) further than this from up: wrong axis

_K = {name: i for i, name in enumerate(BODY_KEYPOINTS)}


def up_rotation(up: str) -> FloatArray:
    """(3, 3) proper rotation taking the file's ``up`` axis to +z."""
    if up not in UP_AXES:
        raise ConfigError(f"observer.up={up!r} is not an axis; valid: {choices(UP_AXES)}")
    axis = up.lstrip("-")
    # Cyclic permutations (det +1) bringing the axis to z.
    R = {
        "z": np.eye(3),
        "y": np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
        "x": np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
    }[axis]
    if up.startswith("-"):
        R = np.diag([1.0, -1.0, -1.0]) @ R  # half a turn about x flips z
    return R


def _median_length(a: FloatArray, b: FloatArray) -> float:
    d = np.linalg.norm(a - b, axis=-1)
    d = d[np.isfinite(d)]
    return float(np.median(d)) if d.size else float("nan")


def check_units(lm: Landmarks, units: str, where: str) -> None:
    """Raise when the arm and shoulder lengths are implausible in ``units`` [m per unit],
    suggesting the unit that would make them plausible."""
    body = lm.body
    lengths: dict[str, float] = {
        "shoulder width": _median_length(
            body[:, _K["left_shoulder"]], body[:, _K["right_shoulder"]]
        ),
    }
    for side in ("left", "right"):
        sh, el, wr = (body[:, _K[f"{side}_{j}"]] for j in ("shoulder", "elbow", "wrist"))
        lengths[f"{side} upper arm"] = _median_length(sh, el)
        lengths[f"{side} forearm"] = _median_length(el, wr)
    scale = UNITS[units]
    for name, value in lengths.items():
        low, high = BONE_RANGES_M[name.removeprefix("left ").removeprefix("right ")]
        metres = value * scale
        if not np.isfinite(metres) or low <= metres <= high:
            continue
        fits = [u for u, s in UNITS.items() if low <= value * s <= high]
        hint = (
            f"; observer.units={fits[0]} would give {value * UNITS[fits[0]]:.3g} m" if fits else ""
        )
        raise InputError(
            f"{where}: the {name} is {metres:.3g} m with observer.units={units} (plausible: "
            f"{low:g}-{high:g} m): check observer.units (valid: {choices(UNITS)}) and "
            f"observer.layout{hint}"
        )


def check_up(lm: Landmarks, up: str, where: str) -> None:
    """Raise when the spine (hip midpoint -> neck) does not point along ``up``."""
    hips = 0.5 * (lm.body[:, _K["left_hip"]] + lm.body[:, _K["right_hip"]])
    spine = lm.body[:, _K["neck"]] - hips
    spine = spine[np.isfinite(spine).all(axis=1)]
    if not spine.size:
        return
    direction = unit(np.median(spine, axis=0))
    up_vec = up_rotation(up).T @ np.array([0.0, 0.0, 1.0])
    tilt = float(np.degrees(np.arccos(np.clip(direction @ up_vec, -1.0, 1.0))))
    if tilt > MAX_SPINE_TILT_DEG:
        k = int(np.argmax(np.abs(direction)))
        best = ("-" if direction[k] < 0 else "") + "xyz"[k]
        raise InputError(
            f"{where}: with observer.up={up} the spine (hips to neck) leans {tilt:.0f}° from "
            f"up; it points along {best!r} in the file: set observer.up={best} (valid: "
            f"{choices(UP_AXES)})"
        )


class PersonFrame(NamedTuple):
    """Landmarks in the person frame (module docstring) and what was inferred."""

    body: FloatArray  # (T, K, 3) [m]
    hands: FloatArray  # (T, 2, 21, 3) [m]
    notes: tuple[str, ...]


def to_person_frame(lm: Landmarks, units: str, up: str, where: str) -> PersonFrame:
    """Scale, turn upright, face +x and centre a file's landmarks; checked on the way."""
    if units not in UNITS:
        raise ConfigError(f"observer.units={units!r} is not a unit; valid: {choices(UNITS)}")
    R_up = up_rotation(up)
    check_units(lm, units, where)
    check_up(lm, up, where)
    scale = UNITS[units]
    body = scale * lm.body @ R_up.T
    hands = scale * lm.hands @ R_up.T
    front = scale * lm.front @ R_up.T
    notes: list[str] = []
    forward = _facing(body)
    if forward is None:
        forward = np.array([1.0, 0.0, 0.0])
        notes.append("no shoulders or hips: the person is taken to face the file's +x (after up)")
    yaw = np.arctan2(forward[1], forward[0])
    c, s = np.cos(-yaw), np.sin(-yaw)
    R_face = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    body, hands, front = body @ R_face.T, hands @ R_face.T, front @ R_face.T
    _check_sides(body, front, where)
    shoulders = body[:, [_K["left_shoulder"], _K["right_shoulder"]]]
    centre_points = shoulders if np.isfinite(shoulders).any() else hands
    centre = np.nanmean(centre_points.reshape(-1, 3), axis=0)
    return PersonFrame(body=body - centre, hands=hands - centre, notes=tuple(notes))


def _facing(body: FloatArray) -> FloatArray | None:
    """(3,) unit horizontal forward from the shoulder line (else the hips), or None."""
    for pair in (("left_shoulder", "right_shoulder"), ("left_hip", "right_hip")):
        left = body[:, _K[pair[0]]] - body[:, _K[pair[1]]]
        left = left[np.isfinite(left).all(axis=1)]
        if left.size:
            # forward = left × up, per frame, then averaged (a turning person faces
            # their mean direction).
            forward = unit(np.cross(left, np.array([0.0, 0.0, 1.0])))
            mean = unit(forward.mean(axis=0) * np.array([1.0, 1.0, 0.0]))
            if np.linalg.norm(mean) > 0:
                return mean
    return None


def _check_sides(body: FloatArray, front: FloatArray, where: str) -> None:
    """Raise when left and right look swapped: the face or toes behind the shoulder line
    (facing +x), or each arm nearer the other side's shoulder."""
    if front.shape[1]:
        ahead = (front[:, :, 1] - front[:, :, 0])[..., 0]  # (T, P) forward offsets [m]
        ahead = ahead[np.isfinite(ahead)]
        if ahead.size and np.median(ahead) < 0:
            raise InputError(
                f"{where}: left and right look swapped: with the facing the shoulder line "
                "gives, the face and feet point backward (a mirrored skeleton, or the "
                "layout's sides labelled the other way): check observer.layout and the "
                "file's left/right joints"
            )
    for side, other in (("left", "right"), ("right", "left")):
        elbow = body[:, _K[f"{side}_elbow"]]
        own = _median_length(elbow, body[:, _K[f"{side}_shoulder"]])
        cross = _median_length(elbow, body[:, _K[f"{other}_shoulder"]])
        if np.isfinite(own) and np.isfinite(cross) and own > cross:
            raise InputError(
                f"{where}: the {side} elbow is nearer the {other} shoulder ({cross:.2f} m) "
                f"than its own ({own:.2f} m): the layout's arm joints are swapped; check "
                "observer.layout"
            )
