"""The rig's per-sequence dimensions (:class:`RigShape`), measured from a frame-wise 3D
estimate, and the torso frames they are measured in -- numpy only.

Apart from the torch rig (:mod:`.model`) so that what needs only the dimensions (the 2D
lift of :mod:`retarget_plugins.observers.lift2d`, which the pose-file observer imports
when plugins register) does not import torch.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from retarget_framework.errors import InputError
from retarget_framework.geometry import unit
from retarget_framework.types import (
    BODY_KEYPOINTS,
    HAND_INDEX,
    HAND_LITTLE,
    HAND_MIDDLE,
    HAND_RING,
    HAND_THUMB,
    HAND_WRIST,
    FloatArray,
)

# Directions here are NaN where undefined (a zero or non-finite vector): "undefined" propagates.
_direction = functools.partial(unit, undefined=np.nan)

SIDE_MIRROR: FloatArray = np.array([[1.0, 1.0, 1.0], [-1.0, 1.0, 1.0]])  # (2, 3) canonical
# left chain -> each side, as a per-axis sign in torso coordinates
# Thumb metacarpal (thumb1) rest direction and flexion direction in the hand frame:
# distal-radial-palmar, flexing across the palm toward the little finger.
THUMB1_REST_DIRECTION: FloatArray = np.array([0.70, 0.60, 0.40])
THUMB1_FLEXION_DIRECTION: FloatArray = np.array([0.0, -0.5, 1.0])

_FINGER_LANDMARKS = (HAND_INDEX, HAND_MIDDLE, HAND_RING, HAND_LITTLE)
_KP = {name: i for i, name in enumerate(BODY_KEYPOINTS)}
MIN_SEGMENT = 1e-3  # [m] shorter measured segments are rejected as degenerate


def _finite_rows(x: FloatArray) -> np.ndarray:
    return np.all(np.isfinite(x), axis=-1)


@dataclass(frozen=True)
class RigShape:
    """Per-sequence body and hand dimensions [m] (fixed during optimisation).

    Attributes:
        clavicle: (2, 3) neck -> shoulder at rest, torso frame (X left, Y up, Z forward).
        upper_arm: (2,) shoulder -> elbow length.
        forearm: (2,) elbow -> wrist length.
        finger_mcp: (2, 4, 3) MCPs of index, middle, ring, little in the canonical hand
            frame (x distal, y radial, z palmar; the right hand mirrored).
        finger_phalanges: (2, 4, 3) proximal, middle, distal phalanx lengths.
        thumb_cmc: (2, 3) thumb landmark 1 at rest in the canonical hand frame.
        thumb_segments: (2, 3) landmark 1->2, 2->3, 3->4 (tip) lengths.
        scale: uniform factor on every length (1 = the lengths as stored).
    """

    clavicle: FloatArray
    upper_arm: FloatArray
    forearm: FloatArray
    finger_mcp: FloatArray
    finger_phalanges: FloatArray
    thumb_cmc: FloatArray
    thumb_segments: FloatArray
    scale: float = 1.0

    def __post_init__(self) -> None:
        shapes = {
            "clavicle": (2, 3),
            "upper_arm": (2,),
            "forearm": (2,),
            "finger_mcp": (2, 4, 3),
            "finger_phalanges": (2, 4, 3),
            "thumb_cmc": (2, 3),
            "thumb_segments": (2, 3),
        }
        for name, shape in shapes.items():
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise InputError(
                    f"RigShape.{name} must be a finite array of shape {shape}, got {value.shape}"
                )
            object.__setattr__(self, name, value)
        lengths = [self.upper_arm, self.forearm, self.finger_phalanges, self.thumb_segments]
        if min(float(v.min()) for v in lengths) <= 0 or not self.scale > 0:
            raise InputError("RigShape lengths and scale must be positive")

    @classmethod
    def default(cls) -> RigShape:
        """An adult of average proportions (the demo observer's skeleton, with the index
        and little MCPs at one palmar depth so the hand frame is the one their landmarks
        define: x toward the middle MCP, y along index − little)."""
        mcp = np.array(
            [
                [0.084, 0.023, 0.004],
                [0.088, 0.0, 0.0],
                [0.083, -0.019, 0.002],
                [0.074, -0.036, 0.004],
            ]
        )
        phalanges = np.array(
            [
                [0.040, 0.023, 0.019],
                [0.045, 0.027, 0.020],
                [0.042, 0.026, 0.020],
                [0.033, 0.019, 0.018],
            ]
        )
        return cls(
            clavicle=np.array([[0.19, -0.04, 0.01], [-0.19, -0.04, 0.01]]),
            upper_arm=np.array([0.30, 0.30]),
            forearm=np.array([0.25, 0.25]),
            finger_mcp=np.stack([mcp, mcp]),
            finger_phalanges=np.stack([phalanges, phalanges]),
            thumb_cmc=np.array([[0.022, 0.019, 0.010]] * 2),
            thumb_segments=np.array([[0.045, 0.032, 0.026]] * 2),
        )

    @classmethod
    def from_observations(
        cls, init_body_3d: FloatArray, init_hand_3d: FloatArray | None, valid: np.ndarray
    ) -> RigShape:
        """Median dimensions over valid frames of a frame-wise 3D estimate (camera [m]).

        ``init_body_3d`` (T, K, 3) uses :data:`~retarget_framework.types.BODY_KEYPOINTS`,
        ``init_hand_3d`` (T, 2, 21, 3) OpenPose order or ``None``, ``valid`` (T,). NaN
        landmarks are skipped per quantity. A quantity never measured keeps the
        :meth:`default` value; a hand never seen copies the other hand, else the default.
        """
        body = np.asarray(init_body_3d, dtype=np.float64)
        valid = np.asarray(valid, dtype=bool)
        if body.ndim != 3 or body.shape[1:] != (len(BODY_KEYPOINTS), 3):
            raise InputError(
                f"init_body_3d has shape {body.shape}, expected (T, {len(BODY_KEYPOINTS)}, 3)"
            )
        if valid.shape != body.shape[:1]:
            raise InputError(f"valid has shape {valid.shape}, expected ({body.shape[0]},)")
        d = cls.default()
        R, origin = torso_frames(body)
        clavicle, upper, fore = d.clavicle.copy(), d.upper_arm.copy(), d.forearm.copy()
        for s, side in enumerate(("left", "right")):
            sh, el, wr = (body[:, _KP[f"{side}_{j}"]] for j in ("shoulder", "elbow", "wrist"))
            local = np.einsum("tji,tj->ti", R, sh - origin)
            ok = valid & _finite_rows(local)
            if ok.any():
                clavicle[s] = np.median(local[ok], axis=0)
            upper[s] = _median_length(el - sh, valid, upper[s])
            fore[s] = _median_length(wr - el, valid, fore[s])
        measured = [_hand_dimensions(init_hand_3d, valid, s) for s in (0, 1)]
        hands = []
        for s in (0, 1):
            h = measured[s] if measured[s] is not None else measured[1 - s]
            if h is None:
                h = (d.finger_mcp[s], d.finger_phalanges[s], d.thumb_cmc[s], d.thumb_segments[s])
            hands.append(h)
        mcp, phal, cmc, thumb = (np.stack([h[i] for h in hands]) for i in range(4))
        return cls(clavicle, upper, fore, mcp, phal, cmc, thumb)


def nearest_true(mask: np.ndarray) -> np.ndarray:
    """(T,) index of the nearest true entry of a (T,) mask with at least one true entry
    (the earlier one on a tie), in O(T log T) time and O(T) memory: a dense |i - j| table
    is T² (800 MB at 10,000 frames)."""
    good = np.flatnonzero(mask)
    idx = np.arange(mask.shape[0])
    after = np.searchsorted(good, idx).clip(max=good.size - 1)
    before = (after - 1).clip(min=0)
    take_before = np.abs(idx - good[before]) <= np.abs(good[after] - idx)
    return np.where(take_before, good[before], good[after])


def _median_length(v: FloatArray, valid: np.ndarray, fallback: float) -> float:
    n = np.linalg.norm(v, axis=-1)
    ok = valid & np.isfinite(n) & (n > MIN_SEGMENT)
    return float(np.median(n[ok])) if ok.any() else float(fallback)


def _hand_dimensions(
    hands: FloatArray | None, valid: np.ndarray, side: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None:
    """Median (mcp (4,3), phalanges (4,3), thumb_cmc (3,), thumb_segments (3,)) or None."""
    if hands is None:
        return None
    pts = np.asarray(hands, dtype=np.float64)[:, side] * SIDE_MIRROR[side]  # left-handed
    ok = valid & np.all(np.isfinite(pts), axis=(1, 2))
    if not ok.any():
        return None
    pts = pts[ok]
    frame = _palm_frame_np(pts)  # (n, 3, 3)
    local = np.einsum("nji,nkj->nki", frame, pts - pts[:, HAND_WRIST, None])
    mcp = np.median(local[:, [f[0] for f in _FINGER_LANDMARKS]], axis=0)
    seg = np.linalg.norm(np.diff(pts[:, np.array(_FINGER_LANDMARKS)], axis=2), axis=-1)
    thumb = np.linalg.norm(np.diff(pts[:, np.array(HAND_THUMB)], axis=1), axis=-1)
    return (
        mcp,
        np.median(seg, axis=0),
        np.median(local[:, HAND_THUMB[0]], axis=0),
        np.median(thumb, axis=0),
    )


def _palm_frame_np(pts: FloatArray) -> FloatArray:
    """(n, 3, 3) canonical hand frames (x distal, y radial, z palmar) of left-handed points."""
    x = pts[:, HAND_MIDDLE[0]] - pts[:, HAND_WRIST]
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    y = pts[:, HAND_INDEX[0]] - pts[:, HAND_LITTLE[0]]
    y -= np.sum(y * x, axis=-1, keepdims=True) * x
    y /= np.linalg.norm(y, axis=-1, keepdims=True)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def torso_frames(body_3d: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Torso rotation (T, 3, 3) and origin (T, 3) in camera coordinates from body keypoints.

    X = right -> left shoulder; up = hip centre -> shoulder centre (camera −y where hips
    are missing); Z = X × up; Y = Z × X. The shoulders, not the hips, set the lateral axis
    because signing and grasping videos often crop the hips. The origin is the neck, or
    the shoulder midpoint where the neck is missing. Frames lacking shoulders give NaN.
    """
    body = np.asarray(body_3d, dtype=np.float64)
    ls, rs = body[:, _KP["left_shoulder"]], body[:, _KP["right_shoulder"]]
    mid = 0.5 * (ls + rs)
    neck = body[:, _KP["neck"]]
    origin = np.where(_finite_rows(neck)[:, None], neck, mid)
    hips = 0.5 * (body[:, _KP["left_hip"]] + body[:, _KP["right_hip"]])
    up = np.where(_finite_rows(hips)[:, None], mid - hips, np.array([0.0, -1.0, 0.0]))
    X = _direction(ls - rs)
    Z = _direction(np.cross(X, up))
    Y = np.cross(Z, X)
    return np.stack([X, Y, Z], axis=-1), origin
