"""Stereo depth of a mask: OpenCV semi-global block matching (SGBM) with 64 disparity levels.

As "Vehicle Detection, Tracking and Behavior Analysis with Enhancing Depth Information" does it:
the disparity map of a rectified pair (left image as reference), depth ``Z = fx * baseline / d``
per pixel, and the median depth over the object's mask. 64 levels at KITTI's fx = 721 px and
0.54 m baseline reach down to about 6 m; nearer objects have no valid disparity and get no
stereo depth. The leftmost ``num_disparities`` columns have no match in the right image either.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

NUM_DISPARITIES = 64


class StereoMatcher:
    """``cv2.StereoSGBM`` with the usual smoothness penalties ``P1 = 8 * C * b^2``, ``P2 = 32 * C * b^2``."""

    def __init__(self, num_disparities: int = NUM_DISPARITIES, block_size: int = 5) -> None:
        if num_disparities < 16 or num_disparities % 16:
            raise ValueError(f"num_disparities: expected a positive multiple of 16, got {num_disparities}")
        if block_size < 1 or block_size % 2 == 0:
            raise ValueError(f"block_size: expected an odd positive size, got {block_size}")
        self.num_disparities = num_disparities
        self.block_size = block_size

    def disparity(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """``float32 [H, W]`` disparity in pixels of the left image; NaN where no match was found."""
        if left.shape != right.shape:
            raise ValueError(f"stereo pair: left {left.shape} and right {right.shape} images differ in size")
        channels = 1 if left.ndim == 2 else left.shape[2]
        matcher = cv2.StereoSGBM_create(
            minDisparity=0,
            numDisparities=self.num_disparities,
            blockSize=self.block_size,
            P1=8 * channels * self.block_size**2,
            P2=32 * channels * self.block_size**2,
            uniquenessRatio=10,
            speckleWindowSize=100,
            speckleRange=2,
            disp12MaxDiff=1,
            mode=cv2.STEREO_SGBM_MODE_SGBM,
        )
        raw = matcher.compute(np.ascontiguousarray(left), np.ascontiguousarray(right))
        disparity = raw.astype(np.float32) / 16.0  # fixed point, 4 fractional bits
        disparity[raw <= 0] = np.nan
        return disparity


def mask_depth(disparity: np.ndarray, mask: np.ndarray, fx: float, baseline: float) -> float:
    """Median of ``fx * baseline / d`` over the mask's pixels with a valid disparity; NaN if none."""
    if disparity.shape != mask.shape:
        raise ValueError(f"mask {mask.shape} and disparity {disparity.shape} differ in size")
    values = disparity[mask.astype(bool)]
    values = values[np.isfinite(values) & (values > 0)]
    if values.size == 0:
        return math.nan
    return float(np.median(fx * baseline / values))
