"""The camera of saved SAM 3D Body outputs: intrinsics from the config or the files, the
pinhole the files' own keypoints imply, and how far the 3D keypoints reproject from the 2D."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.geometry import project
from retarget_framework.types import FloatArray
from retarget_plugins.observers.mhr70 import N_MHR70
from retarget_plugins.observers.sam3d_body.reader import OPTIONAL_KEYS, REQUIRED_KEYS, PersonFrames

__all__ = ["camera_points", "fit_pinhole", "reprojection_error_px", "resolve_camera"]

FOCAL_SPREAD_NOTE = 1e-3  # relative per-frame focal spread worth a note


def fit_pinhole(points_camera: FloatArray, pixels: FloatArray) -> tuple[float, float, float]:
    """Least-squares (f, cx, cy) [px] of ``u = f·x/z + cx, v = f·y/z + cy`` (fx = fy).

    Args:
        points_camera: (N, 3) camera points [m], z > 0.
        pixels: (N, 2) their image positions [px].
    """
    xy = points_camera[:, :2] / points_camera[:, 2:3]
    N = xy.shape[0]
    A = np.zeros((2 * N, 3))
    A[:N, 0], A[:N, 1] = xy[:, 0], 1.0
    A[N:, 0], A[N:, 2] = xy[:, 1], 1.0
    (f, cx, cy), *_ = np.linalg.lstsq(A, np.concatenate([pixels[:, 0], pixels[:, 1]]), rcond=None)
    return float(f), float(cx), float(cy)


def camera_points(frames: PersonFrames, key: str = "pred_keypoints_3d") -> FloatArray:
    """(T, N, 3) ``key`` + ``pred_cam_t`` in camera coordinates [m]; NaN on invalid frames."""
    n = REQUIRED_KEYS.get(key, OPTIONAL_KEYS.get(key))
    assert n is not None
    points = frames.stack(key, n)
    cam_t = frames.stack("pred_cam_t", (3,))
    if points is None or cam_t is None:
        raise InputError(f"{frames.directory}: some valid frames lack {key!r}")
    return points + cam_t[:, None, :]


def resolve_camera(
    frames: PersonFrames,
    *,
    focal_px: float | None,
    image_size: Sequence[int] | None,
    principal_px: Sequence[float] | None,
) -> tuple[FloatArray, tuple[int, int], list[str]]:
    """Intrinsics (3, 3) and image size (w, h) from the config, else the files.

    Raises:
        InputError: neither gives the focal length or the image size; the message gives
            the values the files' own 2D/3D keypoints imply.
    """
    notes: list[str] = []
    if image_size is not None:
        if len(image_size) != 2 or min(image_size) <= 0:
            raise ConfigError(
                f"observer.image_size must be [width, height] in pixels, got {list(image_size)}"
            )
        size = (int(image_size[0]), int(image_size[1]))
    elif frames.image_size is not None:
        size = frames.image_size
    else:
        size = None
    focals = frames.stack("focal_length", ())
    if focal_px is not None:
        if not (np.isfinite(focal_px) and focal_px > 0):
            raise ConfigError(f"observer.focal_px must be a positive number, got {focal_px}")
        focal = float(focal_px)
    elif focals is not None:
        f_valid = focals[frames.valid]
        focal = float(np.median(f_valid))
        if np.ptp(f_valid) > FOCAL_SPREAD_NOTE * focal:
            notes.append(
                f"focal_length varies over frames ({f_valid.min():.1f}-{f_valid.max():.1f} px); "
                f"using the median {focal:.1f} px"
            )
    else:
        focal = None
    if focal is None or size is None:
        valid = frames.valid
        points = camera_points(frames)[valid].reshape(-1, 3)
        pixels = frames.stack("pred_keypoints_2d", (N_MHR70, 2))
        assert pixels is not None
        f_fit, cx, cy = fit_pinhole(points, pixels[valid].reshape(-1, 2))
        lacking = [
            name
            for name, value in (("observer.focal_px", focal), ("observer.image_size", size))
            if value is None
        ]
        raise InputError(
            f"{frames.directory}: the files store no "
            + " and no ".join(
                {"observer.focal_px": "focal_length", "observer.image_size": "mask (image size)"}[n]
                for n in lacking
            )
            + f"; set {' and '.join(lacking)}. The files' own 2D and 3D keypoints imply "
            f"focal ≈ {f_fit:.2f} px and principal point ≈ ({cx:.1f}, {cy:.1f}) px, i.e. "
            f"image_size=[{round(2 * cx)},{round(2 * cy)}] if it is the image centre"
        )
    if principal_px is not None:
        if len(principal_px) != 2:
            raise ConfigError(f"observer.principal_px must be [cx, cy], got {list(principal_px)}")
        cx, cy = float(principal_px[0]), float(principal_px[1])
    else:
        cx, cy = size[0] / 2.0, size[1] / 2.0
    K = np.array([[focal, 0.0, cx], [0.0, focal, cy], [0.0, 0.0, 1.0]])
    return K, size, notes


def reprojection_error_px(frames: PersonFrames, K: FloatArray) -> FloatArray:
    """(T, 70) |project(kp3d + cam_t) - pred_keypoints_2d| [px]; NaN on invalid frames."""
    pixels = frames.stack("pred_keypoints_2d", (N_MHR70, 2))
    assert pixels is not None
    return np.linalg.norm(project(camera_points(frames), K) - pixels, axis=-1)
