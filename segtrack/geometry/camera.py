"""Pinhole camera: project camera points to pixels and pixels to viewing rays.

Camera coordinates are KITTI's: X right, Y down, Z forward (metres). Pixel ``(u, v)`` has the
centre of pixel column ``u`` and row ``v`` at integer values, as the intrinsics are written.
"""

from __future__ import annotations

import numpy as np

from segtrack.geometry.calib import CameraIntrinsics


class PinholeCamera:
    """Projection with intrinsics ``K``; no distortion (KITTI images are rectified)."""

    def __init__(self, intrinsics: CameraIntrinsics) -> None:
        self.intrinsics = intrinsics
        self.fx, self.fy, self.cx, self.cy = intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy

    @property
    def matrix(self) -> np.ndarray:
        """``float64 [3, 3]`` intrinsic matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, points: np.ndarray) -> np.ndarray:
        """``[N, 2]`` pixels of ``[N, 3]`` camera points; NaN for points not in front (Z <= 0)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        z = points[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.fx * points[:, 0] / z + self.cx
            v = self.fy * points[:, 1] / z + self.cy
        uv = np.stack([u, v], axis=1)
        uv[z <= 0] = np.nan
        return uv

    def rays(self, pixels: np.ndarray) -> np.ndarray:
        """``[N, 3]`` viewing directions (Z component 1) through ``[N, 2]`` pixels."""
        pixels = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        return np.stack(
            [(pixels[:, 0] - self.cx) / self.fx, (pixels[:, 1] - self.cy) / self.fy, np.ones(len(pixels))], axis=1
        )

    def back_project(self, pixels: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """``[N, 3]`` camera points at depth ``Z = depth`` (``[N]``) along the rays of ``pixels``."""
        return self.rays(pixels) * np.asarray(depth, dtype=np.float64).reshape(-1, 1)
