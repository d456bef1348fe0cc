"""The virtual pinhole camera that films a mocap sequence in the person frame.

The camera stands ``distance_m`` from the vertical axis through the person's mean
shoulder midpoint, ``height_m`` above (negative: below) the shoulders, turned
``yaw_deg`` about that axis from straight in front (+ toward the person's left), its
optical axis horizontal and aimed at that axis. ``yaw_deg=0, height_m=-0.2,
distance_m=2.5`` is the demo's frontal camera.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from retarget_framework.ranges import between, greater, ranges
from retarget_framework.types import FloatArray


@ranges(
    distance_m=greater(0.3, "[m] from the camera to the person's vertical axis"),
    height_m=between(-5.0, 5.0, "[m] above the mean shoulder height"),
    yaw_deg=between(-180.0, 180.0, "[deg] about the vertical, + toward the person's left"),
    focal_px=greater(0.0, "[px]"),
)
@dataclass
class VirtualCamera:
    """Pose and intrinsics of ``observer.virtual`` (module docstring).

    Attributes:
        distance_m: horizontal distance from the camera to the person's axis [m].
        height_m: camera height relative to the mean shoulder height [m].
        yaw_deg: camera moved around the person toward the person's left (+) [deg].
        focal_px: focal length [px].
        image_size: (width, height) [px]; the principal point is the image centre.
    """

    distance_m: float = 2.5
    height_m: float = -0.2
    yaw_deg: float = 0.0
    focal_px: float = 600.0
    image_size: list[int] = field(default_factory=lambda: [640, 480])

    def intrinsics(self) -> FloatArray:
        """(3, 3) pinhole matrix [px]."""
        w, h = self.image_size
        f = self.focal_px
        return np.array([[f, 0.0, w / 2.0], [0.0, f, h / 2.0], [0.0, 0.0, 1.0]])

    def extrinsics(self) -> tuple[FloatArray, FloatArray]:
        """(3, 3) rotation and (3,) translation [m] of ``p_camera = R · p_person + t``."""
        yaw = np.deg2rad(self.yaw_deg)
        towards_camera = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        centre = self.distance_m * towards_camera + np.array([0.0, 0.0, self.height_m])
        z_cam = -towards_camera  # optical axis, toward the person
        y_cam = np.array([0.0, 0.0, -1.0])  # image down = person frame down
        x_cam = np.cross(y_cam, z_cam)
        R = np.stack([x_cam, y_cam, z_cam])  # rows: camera axes in the person frame
        return R, -R @ centre

    def to_camera(self, points_person: FloatArray) -> FloatArray:
        """(..., 3) person-frame points [m] -> camera coordinates (OpenCV axes) [m]."""
        R, t = self.extrinsics()
        return points_person @ R.T + t
