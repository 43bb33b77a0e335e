"""The road plane in camera coordinates, and where viewing rays meet it.

A flat road below a camera at height ``h`` with pitch ``theta`` (positive: the camera looks
down) is the plane ``n . X = h`` with ``n = (0, cos theta, sin theta)`` in camera coordinates
(Y down). KITTI's rig is level to within about a degree, 1.65 m above the road.
"""

from __future__ import annotations

import math

import numpy as np

#: KITTI's camera height above the road (the rig description of the dataset paper).
KITTI_CAMERA_HEIGHT = 1.65


class GroundPlane:
    """``normal . X = height``: ``normal`` is a unit vector pointing from the camera down to the road."""

    def __init__(self, normal: np.ndarray, height: float) -> None:
        normal = np.asarray(normal, dtype=np.float64).reshape(3)
        norm = float(np.linalg.norm(normal))
        if not norm > 0:
            raise ValueError("ground normal: expected a non-zero vector")
        if not (math.isfinite(height) and height > 0):
            raise ValueError(f"camera_height: expected a positive height in metres, got {height}")
        self.normal = normal / norm
        self.height = float(height)

    @classmethod
    def from_camera_height(cls, height: float = KITTI_CAMERA_HEIGHT, pitch: float = 0.0) -> "GroundPlane":
        """The road ``height`` metres below a camera pitched down by ``pitch`` radians."""
        return cls(np.array([0.0, math.cos(pitch), math.sin(pitch)]), height)

    def intersect(self, rays: np.ndarray) -> np.ndarray:
        """``[N, 3]`` points where rays from the camera centre meet the road; NaN where a ray
        points at or above the horizon (it never reaches the road ahead)."""
        rays = np.asarray(rays, dtype=np.float64).reshape(-1, 3)
        denom = rays @ self.normal
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(denom > 1e-12, self.height / denom, np.nan)
        return rays * scale[:, None]

    def distance_to(self, points: np.ndarray) -> np.ndarray:
        """``[N]`` height of camera points above the road (positive above it)."""
        return self.height - np.asarray(points, dtype=np.float64).reshape(-1, 3) @ self.normal
