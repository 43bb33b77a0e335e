"""Stereo depth on a rendered pair with known disparity: SGBM (64 levels) and the mask's median depth."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from segtrack.geometry.stereo import StereoMatcher, mask_depth

FX, BASELINE = 721.5377, 0.5371505882506209  # KITTI sequence 0000


def _render_pair(height: int = 120, width: int = 320) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A textured road-like background at disparity 12 and a box in front at disparity 40.

    A scene point at left column ``x`` appears in the right image at ``x - d``: the right image
    is the left one with each layer shifted left by its disparity.
    """
    rng = np.random.default_rng(0)
    background = cv2.GaussianBlur(rng.integers(0, 256, (height, width + 64)).astype(np.uint8), (3, 3), 0)
    box_texture = cv2.GaussianBlur(rng.integers(0, 256, (height, width + 64)).astype(np.uint8), (3, 3), 0)
    box = np.zeros((height, width), dtype=bool)
    box[30:100, 150:230] = True
    truth = np.where(box, 40.0, 12.0)
    left = np.where(box, box_texture[:, :width], background[:, :width])
    right = np.empty_like(left)
    cols = np.arange(width)
    for y in range(height):
        # Right pixel (y, xr) sees the nearest layer whose left column xr + d lies on it.
        from_box = box[y, np.clip(cols + 40, 0, width - 1)] & (cols + 40 < width)
        right[y] = np.where(from_box, box_texture[y, np.clip(cols + 40, 0, width + 63)], background[y, cols + 12])
    return left, right, truth, box


def test_sgbm_recovers_known_disparity_and_depth() -> None:
    left, right, truth, box = _render_pair()
    disparity = StereoMatcher().disparity(left, right)
    inner = np.zeros_like(box)
    inner[35:95, 155:225] = True  # away from the box's occlusion edges
    valid = np.isfinite(disparity) & inner
    assert valid.mean() / inner.mean() > 0.9
    assert np.median(disparity[valid]) == pytest.approx(40.0, abs=0.1)
    background = np.isfinite(disparity) & ~box
    background[:, :80] = False  # the leftmost 64 columns have no match
    assert np.median(disparity[background]) == pytest.approx(12.0, abs=0.1)
    depth = mask_depth(disparity, box, FX, BASELINE)
    assert depth == pytest.approx(FX * BASELINE / 40.0, rel=0.01)  # 9.69 m
    assert mask_depth(disparity, ~box & (np.arange(box.shape[1]) > 80)[None, :], FX, BASELINE) == pytest.approx(FX * BASELINE / 12.0, rel=0.01)


def test_stereo_input_errors_and_empty_mask() -> None:
    with pytest.raises(ValueError, match="num_disparities: expected a positive multiple of 16"):
        StereoMatcher(num_disparities=60)
    with pytest.raises(ValueError, match="block_size: expected an odd"):
        StereoMatcher(block_size=4)
    with pytest.raises(ValueError, match=r"stereo pair: left \(10, 20\) and right \(10, 21\)"):
        StereoMatcher().disparity(np.zeros((10, 20), np.uint8), np.zeros((10, 21), np.uint8))
    assert math.isnan(mask_depth(np.full((4, 4), np.nan, np.float32), np.ones((4, 4), bool), FX, BASELINE))
