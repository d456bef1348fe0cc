"""MediaPipe's raw output of one video (:class:`Perception`) and its array form, which the
perception cache stores and reads back (validating what it reads)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from retarget_framework.types import BoolArray, FloatArray, IntArray

__all__ = ["MAX_HANDS", "Perception"]

MAX_HANDS = 2  # MediaPipe Hands detection slots per frame


@dataclass(frozen=True)
class Perception:
    """Raw MediaPipe output of one video (what the cache stores), MediaPipe's conventions.

    Shapes: ``T`` frames, ``D`` = :data:`MAX_HANDS` hand slots in MediaPipe's order.
    """

    width: int  # [px]
    height: int  # [px]
    fps: float  # [frames/s]
    seconds: float  # wall time of the MediaPipe pass [s]
    pose_found: BoolArray  # (T,)
    pose_norm: FloatArray  # (T, 33, 3) x, y / image size; z relative depth (x scale)
    pose_visibility: FloatArray  # (T, 33)
    pose_world: FloatArray  # (T, 33, 3) [m], hip-centred, camera-aligned axes
    hand_found: BoolArray  # (T, D)
    hand_norm: FloatArray  # (T, D, 21, 3) x, y / image size; z relative to the wrist
    hand_world: FloatArray  # (T, D, 21, 3) [m], origin near the hand centre
    hand_label: IntArray  # (T, D) MediaPipe label: 0 "Left", 1 "Right", -1 none
    hand_score: FloatArray  # (T, D) label score

    @property
    def frames(self) -> int:
        return int(self.pose_found.shape[0])

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "size": np.array([self.width, self.height], dtype=np.int64),
            "fps": np.array(self.fps),
            "seconds": np.array(self.seconds),
            "pose_found": self.pose_found,
            "pose_norm": self.pose_norm,
            "pose_visibility": self.pose_visibility,
            "pose_world": self.pose_world,
            "hand_found": self.hand_found,
            "hand_norm": self.hand_norm,
            "hand_world": self.hand_world,
            "hand_label": self.hand_label,
            "hand_score": self.hand_score,
        }

    @classmethod
    def from_arrays(cls, data: Any) -> Perception:
        """Rebuild from :meth:`arrays` (a cache file).

        Raises:
            ValueError: an array is missing, not numeric or of the wrong shape (a damaged
                or foreign cache entry; the caller recomputes it).
        """
        width, height = (int(v) for v in data["size"])
        fps, seconds = (_scalar(data, name) for name in ("fps", "seconds"))
        if width <= 0 or height <= 0 or not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"invalid size {width}x{height} or frame rate {fps}")
        arrays = {name: np.asarray(data[name]) for name in _CACHE_SHAPES}
        T = arrays["pose_found"].shape[0] if arrays["pose_found"].ndim else -1
        for name, shape in _CACHE_SHAPES.items():
            value = arrays[name]
            want = (T, *shape)
            kinds, dtype = _CACHE_KINDS.get(name, ("biuf", np.float64))
            if value.shape != want or value.dtype.kind not in kinds:
                raise ValueError(
                    f"{name} is {value.dtype} {value.shape}, expected {np.dtype(dtype)} {want}"
                )
            arrays[name] = value.astype(dtype, copy=False)
        return cls(width=width, height=height, fps=fps, seconds=seconds, **arrays)


# Per-frame shapes of the cached arrays (after the leading T axis).
_CACHE_SHAPES: dict[str, tuple[int, ...]] = {
    "pose_found": (),
    "pose_norm": (33, 3),
    "pose_visibility": (33,),
    "pose_world": (33, 3),
    "hand_found": (MAX_HANDS,),
    "hand_norm": (MAX_HANDS, 21, 3),
    "hand_world": (MAX_HANDS, 21, 3),
    "hand_label": (MAX_HANDS,),
    "hand_score": (MAX_HANDS,),
}
# Array kinds a cache entry may hold and the dtype each is read as (the rest: numbers as
# float64). Masks must be boolean: a float "mask" from a damaged file would fail deep in
# the conversion (numpy's bitwise_and), not here where it is recomputed.
_CACHE_KINDS: dict[str, tuple[str, type]] = {
    "pose_found": ("b", np.bool_),
    "hand_found": ("b", np.bool_),
    "hand_label": ("iu", np.int64),
}


def _scalar(data: Any, name: str) -> float:
    """The one number stored as ``data[name]`` (ValueError for any other shape)."""
    value = np.asarray(data[name], dtype=np.float64)
    if value.size != 1:
        raise ValueError(f"{name} holds {value.size} values, not one")
    return float(value.reshape(()))
