"""Camera, road plane and distance estimators: synthetic geometry with exact answers, and real KITTI labels."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from segtrack.geometry.calib import CameraIntrinsics
from segtrack.geometry.camera import PinholeCamera
from segtrack.geometry.config import GeometryConfig
from segtrack.geometry.distance import ClassPrior, fused_distance, ground_distance, height_distance
from segtrack.geometry.evaluate import BINS, evaluate_distances
from segtrack.geometry.ground import GroundPlane
from segtrack.geometry.measure import measure_masks
from segtrack.geometry.smoothing import DepthFilter, SmoothingConfig

from conftest import KITTI_MOTS, SHARED_DATA

# fy = 1000 and cy = 100.5 put the synthetic objects' edges on pixel boundaries.
CAMERA = CameraIntrinsics(fx=1000.0, fy=1000.0, cx=300.0, cy=100.5, width=640, height=300)
PEDESTRIAN = ClassPrior(height=1.75, width=0.6, length=0.8, contact_offset=0.0, top_offset=0.0, height_sigma=0.08, ground_sigma=0.3)


def test_point_on_the_road_back_projects_to_its_distance() -> None:
    camera = PinholeCamera(CAMERA)
    point = np.array([[2.0, 1.65, 20.0]])
    uv = camera.project(point)
    np.testing.assert_allclose(uv, [[300.0 + 100.0, 100.5 + 82.5]])
    hit = GroundPlane.from_camera_height(1.65).intersect(camera.rays(uv))
    np.testing.assert_allclose(hit, point)
    # A camera pitched down by 2 degrees sees the road plane n . X = h with n = (0, cos, sin).
    pitch = math.radians(2.0)
    plane = GroundPlane.from_camera_height(1.65, pitch)
    on_road = np.array([[-1.0, (1.65 - 30.0 * math.sin(pitch)) / math.cos(pitch), 30.0]])
    np.testing.assert_allclose(plane.distance_to(on_road), [0.0], atol=1e-12)
    np.testing.assert_allclose(plane.intersect(camera.rays(camera.project(on_road))), on_road)
    # At and above the horizon a ray never meets the road.
    assert np.isnan(plane.intersect(np.array([[0.0, -0.1, 1.0]]))).all()
    np.testing.assert_allclose(camera.back_project(uv, [20.0]), point)


def _pedestrian_mask(z: float, u0: int = 280, u1: int = 320) -> np.ndarray:
    """A pedestrian 1.75 m tall standing on the road 1.65 m below the camera at depth z."""
    mask = np.zeros((CAMERA.height, CAMERA.width), dtype=bool)
    top = 100.5 + 1000.0 * (1.65 - 1.75) / z  # upper edge of the top row
    bottom = 100.5 + 1000.0 * 1.65 / z  # lower edge of the bottom row
    mask[int(round(top + 0.5)) : int(round(bottom - 0.5)) + 1, u0:u1] = True
    return mask


def test_estimators_recover_a_known_distance_exactly() -> None:
    (m,) = measure_masks(_pedestrian_mask(10.0)[None])
    assert (m.top, m.bottom, m.v_top, m.v_bottom) == (91, 265, 90.5, 265.5)
    for est in (ground_distance(m, CAMERA, PEDESTRIAN, 1.65), height_distance(m, CAMERA, PEDESTRIAN), fused_distance(m, CAMERA, PEDESTRIAN, 1.65)):
        assert est.z == pytest.approx(10.0, abs=1e-9) and est.reliable
        assert est.x == pytest.approx((299.5 - 300.0) * 10.0 / 1000.0)
    # A taller prior moves the height estimate in proportion; the road cue does not change.
    tall = ClassPrior(**{**PEDESTRIAN.__dict__, "height": 1.925})
    assert height_distance(m, CAMERA, tall).z == pytest.approx(11.0)
    assert ground_distance(m, CAMERA, tall, 1.65).z == pytest.approx(10.0)
    # Fusion weights each depth by its residual's slope over its spread: (beta / 0.3)^2 for the
    # road cue, ((v_b - v_t) / fy / 0.08)^2 for the height cue, beta = 0.165, (v_b - v_t) / fy = 0.175.
    w_ground, w_height = (0.165 / 0.3) ** 2, (0.175 / 0.08) ** 2
    fused = fused_distance(m, CAMERA, tall, 1.65).z
    assert fused == pytest.approx((10.0 * w_ground + 11.0 * w_height) / (w_ground + w_height), rel=1e-12)


def test_occlusion_flags_drop_the_hidden_cue() -> None:
    far = _pedestrian_mask(20.0, 280, 320)  # rows 84..182
    near = np.zeros_like(far)
    near[150:240, 260:340] = True  # reaches lower: in front, hides the far one's feet
    far &= ~near
    m_far, m_near = measure_masks(np.stack([far, near]))
    assert m_far.bottom_occluded and not m_far.top_occluded
    assert not m_near.bottom_occluded and not m_near.top_occluded
    assert not ground_distance(m_far, CAMERA, PEDESTRIAN, 1.65).reliable
    assert not height_distance(m_far, CAMERA, PEDESTRIAN).reliable
    assert not fused_distance(m_far, CAMERA, PEDESTRIAN, 1.65).reliable
    # A mask cut by the bottom of the image hides its ground contact too.
    cut = np.zeros_like(far)
    cut[200:, 100:150] = True
    (m_cut,) = measure_masks(cut[None])
    assert m_cut.touches_bottom and not ground_distance(m_cut, CAMERA, PEDESTRIAN, 1.65).reliable
    with pytest.raises(ValueError, match=r"masks\[0\]: empty mask"):
        measure_masks(np.zeros((1, 4, 4), dtype=bool))


def test_depth_filter_follows_a_constant_velocity_target() -> None:
    filt = DepthFilter(SmoothingConfig(relative_sigma=0.04, acceleration_sigma=2.0, fps=10.0))
    rng = np.random.default_rng(0)
    truth = 30.0 - 0.5 * np.arange(40)  # closing at 5 m/s
    out = [filt.update(t, float(z * (1 + 0.04 * rng.standard_normal())), True) for t, z in enumerate(truth)]
    z_est, rate = out[-1]
    raw_error = 0.04 * truth[-10:].mean()
    assert abs(z_est - truth[-1]) < 0.5 * raw_error * 2
    assert rate == pytest.approx(-5.0, abs=1.0)
    # Noise-free measurements of a constant-velocity target are followed exactly once settled.
    exact = DepthFilter(SmoothingConfig())
    for t, z in enumerate(truth):
        z_est, rate = exact.update(t, float(z), True)
    assert z_est == pytest.approx(truth[-1], abs=1e-3) and rate == pytest.approx(-5.0, abs=1e-2)
    # A missing estimate keeps the last state.
    assert exact.update(40, math.nan, False) == (z_est, rate)


def test_distance_report_on_real_sequence() -> None:
    if not (KITTI_MOTS / "instances_txt").is_dir() or not (SHARED_DATA / "kitti_tracking" / "calib").is_dir():
        pytest.skip(f"KITTI MOTS / tracking data not found under {SHARED_DATA} (set SEGTRACK_SHARED_DATA)")
    report, records = evaluate_distances(KITTI_MOTS, SHARED_DATA / "kitti_tracking", ["0014"], GeometryConfig())
    assert report["default"] == "fused_smoothed"
    assert set(report["estimators"]) == {"ground", "height", "fused", "fused_smoothed"}
    car, ped = report["estimators"]["fused"]["car"], report["estimators"]["fused"]["pedestrian"]
    # Sequence 0014: 320 car and 121 pedestrian masks closer than 40 m link to a label line.
    assert (car["count"], ped["count"]) == (320, 121)
    assert set(car["bins"]) == {label for _, _, label in BINS}
    assert sum(b["count"] for label, b in car["bins"].items() if label != "40+") == 320
    # Measured: fused 0.045 (car) / 0.021 (pedestrian); the road cue alone 0.16 / 0.38 (slopes, kerbs).
    assert car["median_rel_error"] < 0.07 and ped["median_rel_error"] < 0.05
    assert report["estimators"]["ground"]["pedestrian"]["median_rel_error"] > 0.2
    assert car["p90_rel_error"] >= car["median_rel_error"]
    assert all(r.true_z > 0 and r.class_name in ("car", "pedestrian") for r in records)
