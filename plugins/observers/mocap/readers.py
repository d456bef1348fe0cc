"""Reading a motion file into named joint positions: ``.npy``/``.npz`` arrays (T, J, 3)
and BVH files.

Model-parameter files (AMASS and SMPL-X fits: ``poses``, ``betas``, ``trans``...) hold
no positions, and the body model that would give them is not available here: they are
refused with the way out (export the joints of a forward pass).
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import NamedTuple

import numpy as np

from retarget_framework.errors import InputError, choices
from retarget_framework.safe_load import not_a_file
from retarget_framework.types import FloatArray
from retarget_plugins.observers.mocap.bvh import read_bvh
from retarget_plugins.observers.mocap.layouts import (
    BVH,
    LAYOUTS,
    bvh_names,
    infer_layout,
    layout_names,
)

SUFFIXES = (".npy", ".npz", ".bvh")
# npz keys that hold the joint positions, in the order they are looked for.
JOINT_KEYS = ("joints", "joint_positions", "positions", "keypoints3d", "keypoints_3d")
FPS_KEYS = ("fps", "mocap_framerate", "frame_rate", "framerate")
# Keys of model-parameter files (AMASS, SMPL-X fits): they need the body model.
PARAMETER_KEYS = (
    "poses",
    "betas",
    "trans",
    "root_orient",
    "pose_body",
    "pose_hand",
    "global_orient",
    "body_pose",
)


class MotionFile(NamedTuple):
    """A file's joints in its own units and axes, named in the layouts' vocabulary."""

    joints: FloatArray  # (T, J, 3)
    names: tuple[str, ...]  # (J,)
    layout: str
    fps: float | None  # [frames/s], None when the file does not say
    notes: tuple[str, ...]


def read_motion(path: str | Path, layout: str | None) -> MotionFile:
    """Read ``path`` (a ``.npy``, ``.npz`` or ``.bvh`` file) in ``layout`` (None: from the
    file: its joint count, or BVH)."""
    where = f"observer.path={str(path)!r}"
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{where}: {not_a_file(p, 'a ' + '/'.join(SUFFIXES) + ' file')}")
    suffix = p.suffix.lower()
    if suffix not in SUFFIXES:
        raise InputError(
            f"{where}: unknown motion file type {suffix!r}; valid: {choices(SUFFIXES)}"
        )
    if suffix == ".bvh":
        if layout not in (None, BVH):
            raise InputError(f"{where}: a BVH file is in observer.layout={BVH}, not {layout!r}")
        bvh = read_bvh(p)
        return MotionFile(
            joints=bvh.positions,
            names=bvh_names(bvh.names),
            layout=BVH,
            fps=1.0 / bvh.frame_time_s,
            notes=(),
        )
    joints, fps, file_layout = _read_array(p, where)
    if layout == BVH:
        raise InputError(
            f"{where}: observer.layout={BVH} is for .bvh files; valid here: {choices(LAYOUTS)}"
        )
    chosen = layout or file_layout or infer_layout(joints.shape[1], where)
    notes = (
        ()
        if layout or file_layout
        else (f"layout {chosen} inferred from {joints.shape[1]} joints",)
    )
    return MotionFile(
        joints=joints,
        names=layout_names(chosen, joints.shape[1], where),
        layout=chosen,
        fps=fps,
        notes=notes,
    )


def _read_array(p: Path, where: str) -> tuple[FloatArray, float | None, str | None]:
    """(T, J, 3) joints, the file's fps and layout (npz keys ``fps``, ``layout``) if any."""
    fps: float | None = None
    layout: str | None = None
    try:
        if p.suffix.lower() == ".npy":
            array = np.load(p, allow_pickle=False)
        else:
            with np.load(p, allow_pickle=False) as npz:
                keys = list(npz.files)
                key = next((k for k in JOINT_KEYS if k in keys), None)
                if key is None:
                    params = [k for k in PARAMETER_KEYS if k in keys]
                    if params:
                        raise InputError(
                            f"{where}: a model-parameter file (it holds {', '.join(params)}): "
                            "joint positions come from the SMPL-X/SMPL-H body model, which is "
                            "not available here. Export the joints first (the forward pass's "
                            "output.joints, shape (T, J, 3), saved as np.savez(f, joints=..., "
                            "fps=...)) and read that file"
                        )
                    arrays = [k for k in keys if npz[k].ndim == 3]
                    if len(arrays) != 1:
                        raise InputError(
                            f"{where}: no joint positions: expected a (T, J, 3) array under one "
                            f"of the keys {', '.join(JOINT_KEYS)}; the file holds {keys}"
                        )
                    key = arrays[0]
                array = npz[key]
                fps_key = next((k for k in FPS_KEYS if k in keys), None)
                if fps_key is not None:
                    fps = float(np.asarray(npz[fps_key]).reshape(-1)[0])
                if "layout" in keys:
                    layout = str(np.asarray(npz["layout"]).reshape(-1)[0])
    except (OSError, ValueError, zipfile.BadZipFile) as e:
        raise InputError(f"{where}: cannot read the array file ({e})") from e
    if array.ndim != 3 or array.shape[2] != 3 or array.shape[0] < 1:
        raise InputError(f"{where}: joints have shape {array.shape}; expected (T, J, 3)")
    if not np.issubdtype(array.dtype, np.number):
        raise InputError(f"{where}: joints are of type {array.dtype}; expected numbers")
    joints = np.asarray(array, dtype=np.float64)
    if not np.isfinite(joints).any(axis=(1, 2)).all():
        raise InputError(f"{where}: some frames hold no finite joint position")
    return joints, fps, layout
