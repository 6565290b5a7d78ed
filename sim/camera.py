"""Pinhole model of the front RGB-D camera and depth back-projection.

MuJoCo cameras look along their local -z with +y up; pixel (u, v) counts from the
top-left corner. Depth is metric distance along the optical axis (m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraIntrinsics:
    """Focal lengths and principal point in pixels, for an image of height x width."""

    fx: float
    fy: float
    cx: float
    cy: float
    height: int
    width: int

    @classmethod
    def from_fovy(cls, fovy_deg: float, height: int, width: int) -> "CameraIntrinsics":
        f = 0.5 * height / np.tan(np.deg2rad(fovy_deg) / 2)
        return cls(fx=f, fy=f, cx=width / 2, cy=height / 2, height=height, width=width)

    def matrix(self) -> np.ndarray:
        """The 3x3 matrix K of the OpenCV convention."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])


def depth_to_points(depth: np.ndarray, intrinsics: CameraIntrinsics, cam_pos: np.ndarray,
                    cam_rot: np.ndarray, max_depth: float = 5.0) -> np.ndarray:
    """World-frame points (N, 3) of the pixels with 0 < depth < max_depth.

    ``cam_rot`` is the camera-to-world rotation (MuJoCo's ``cam_xmat``), ``cam_pos``
    the camera position in the world frame.
    """
    if depth.shape != (intrinsics.height, intrinsics.width):
        raise ValueError(f"depth has shape {depth.shape}, intrinsics expect "
                         f"{(intrinsics.height, intrinsics.width)}")
    v, u = np.nonzero((depth > 0) & (depth < max_depth))
    z = depth[v, u].astype(np.float64)
    # Pixel centres, then MuJoCo's camera frame (x right, y up, looking along -z).
    x = (u + 0.5 - intrinsics.cx) / intrinsics.fx * z
    y = -(v + 0.5 - intrinsics.cy) / intrinsics.fy * z
    points_cam = np.stack([x, y, -z], axis=1)
    return points_cam @ np.asarray(cam_rot).reshape(3, 3).T + np.asarray(cam_pos)
