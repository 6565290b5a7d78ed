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


def pixel_points(depth: np.ndarray, intrinsics: CameraIntrinsics, cam_pos: np.ndarray,
                 cam_rot: np.ndarray) -> np.ndarray:
    """World-frame point (H, W, 3) seen at each pixel centre of a depth image.

    ``cam_rot`` is the camera-to-world rotation (MuJoCo's ``cam_xmat``), ``cam_pos``
    the camera position in the world frame.
    """
    if depth.shape != (intrinsics.height, intrinsics.width):
        raise ValueError(f"depth has shape {depth.shape}, intrinsics expect "
                         f"{(intrinsics.height, intrinsics.width)}")
    v, u = np.indices(depth.shape)
    z = depth.astype(np.float64)
    # Pixel centres, then MuJoCo's camera frame (x right, y up, looking along -z).
    x = (u + 0.5 - intrinsics.cx) / intrinsics.fx * z
    y = -(v + 0.5 - intrinsics.cy) / intrinsics.fy * z
    points_cam = np.stack([x, y, -z], axis=-1)
    return points_cam @ np.asarray(cam_rot).reshape(3, 3).T + np.asarray(cam_pos)


def depth_to_points(depth: np.ndarray, intrinsics: CameraIntrinsics, cam_pos: np.ndarray,
                    cam_rot: np.ndarray, max_depth: float = 5.0) -> np.ndarray:
    """World-frame points (N, 3) of the pixels with 0 < depth < max_depth (see :func:`pixel_points`)."""
    points = pixel_points(depth, intrinsics, cam_pos, cam_rot)
    return points[(depth > 0) & (depth < max_depth)]


def project_points(points: np.ndarray, intrinsics: CameraIntrinsics, cam_pos: np.ndarray,
                   cam_rot: np.ndarray) -> np.ndarray:
    """Pixel coordinates (N, 2) as (u, v), continuous, of world points (N, 3) in front of the camera:
    the inverse of :func:`depth_to_points` (pixel (u, v) covers [u, u + 1) x [v, v + 1))."""
    camera = (np.asarray(points, float) - np.asarray(cam_pos)) @ np.asarray(cam_rot).reshape(3, 3)
    z = -camera[:, 2]
    return np.column_stack([camera[:, 0] / z * intrinsics.fx + intrinsics.cx,
                            -camera[:, 1] / z * intrinsics.fy + intrinsics.cy])


def pixels_to_plane(pixels: np.ndarray, intrinsics: CameraIntrinsics, cam_pos: np.ndarray, cam_rot: np.ndarray,
                    height: float) -> np.ndarray:
    """World points (N, 3) where the rays through pixel centres (N, 2) as (row v, column u)
    meet the horizontal plane z = ``height`` (m)."""
    v, u = np.asarray(pixels, float).T
    rays = np.column_stack([(u + 0.5 - intrinsics.cx) / intrinsics.fx, -(v + 0.5 - intrinsics.cy) / intrinsics.fy,
                            -np.ones(len(u))]) @ np.asarray(cam_rot).reshape(3, 3).T
    scale = (height - cam_pos[2]) / rays[:, 2]
    return np.asarray(cam_pos) + rays * scale[:, None]
