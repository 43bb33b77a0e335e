"""Kalman filter numbers against a hand computation (x coordinate, decoupled from the others)."""

from __future__ import annotations

import numpy as np
import pytest

from segtrack.tracking import KalmanFilter, xyah_to_xyxy, xyxy_to_xyah

# h = 100, std_weight_position = 1/20, std_weight_velocity = 1/160:
#   initial var(cx) = (2 * 5)^2 = 100, var(vcx) = (10 * 0.625)^2 = 39.0625
#   process noise q(cx) = 5^2 = 25, q(vcx) = 0.625^2 = 0.390625, measurement noise r(cx) = 25
P00 = 100.0 + 39.0625 + 25.0  # predicted var(cx) = P00 + 2 P04 + P44 + Q00 with P04 = 0
P04 = 39.0625
P44 = 39.0625 + 0.390625


def _predicted(nsa: bool = False) -> tuple[KalmanFilter, np.ndarray, np.ndarray]:
    kf = KalmanFilter(std_weight_position=1 / 20, std_weight_velocity=1 / 160, std_weight_aspect=0.2, nsa=nsa)
    mean, cov = kf.initiate(np.array([50.0, 60.0, 0.5, 100.0]))
    # var(a) = (0.2 * 0.5)^2: relative aspect noise.
    np.testing.assert_allclose(np.diag(cov)[[0, 2, 3, 4]], [100.0, 0.01, 100.0, 39.0625])
    mean, cov = kf.predict(mean, cov)
    return kf, mean, cov


def test_predict_matches_hand_computation() -> None:
    _, mean, cov = _predicted()
    np.testing.assert_allclose(mean, [50.0, 60.0, 0.5, 100.0, 0, 0, 0, 0])
    assert cov[0, 0] == pytest.approx(P00)
    assert cov[0, 4] == pytest.approx(P04)
    assert cov[4, 4] == pytest.approx(P44)
    assert cov[0, 1] == 0.0
    # var(a): initial (0.2 a)^2 + process (0.1 a)^2 with a = 0.5 (a's velocity variance is ~0).
    assert cov[2, 2] == pytest.approx(0.01 + 0.0025, rel=1e-6)


def test_predict_moves_with_velocity() -> None:
    kf = KalmanFilter()
    mean = np.array([10.0, 20.0, 1.0, 50.0, 2.0, -1.0, 0.0, 0.5])
    new_mean, _ = kf.predict(mean, np.eye(8))
    np.testing.assert_allclose(new_mean[:4], [12.0, 19.0, 1.0, 50.5])


def test_update_matches_hand_computation() -> None:
    kf, mean, cov = _predicted()
    new_mean, new_cov = kf.update(mean, cov, np.array([60.0, 60.0, 0.5, 100.0]))
    s = P00 + 25.0
    assert new_mean[0] == pytest.approx(50.0 + 10.0 * P00 / s)  # 58.6777
    assert new_mean[4] == pytest.approx(10.0 * P04 / s)  # 2.0661
    assert new_mean[1] == pytest.approx(60.0)
    assert new_cov[0, 0] == pytest.approx(P00 * 25.0 / s)  # P - P^2 / S
    assert new_cov[4, 4] == pytest.approx(P44 - P04**2 / s)


def test_nsa_scales_measurement_noise_by_one_minus_score() -> None:
    kf_nsa, mean, cov = _predicted(nsa=True)
    z = np.array([60.0, 60.0, 0.5, 100.0])
    new_mean, _ = kf_nsa.update(mean, cov, z, score=0.8)
    assert new_mean[0] == pytest.approx(50.0 + 10.0 * P00 / (P00 + 0.2 * 25.0))  # 59.7043
    # Without NSA the score is ignored.
    plain, _ = _predicted()[0].update(mean, cov, z, score=0.8)
    assert plain[0] == pytest.approx(50.0 + 10.0 * P00 / (P00 + 25.0))


def test_gating_distance_is_squared_mahalanobis() -> None:
    kf, mean, cov = _predicted()
    d = kf.gating_distance(mean, cov, np.array([[60.0, 60.0, 0.5, 100.0], [50.0, 60.0, 0.5, 100.0]]))
    np.testing.assert_allclose(d, [100.0 / (P00 + 25.0), 0.0], atol=1e-9)


def test_box_conversion_round_trip() -> None:
    boxes = np.array([[10.0, 20.0, 30.0, 60.0]])
    xyah = xyxy_to_xyah(boxes)
    np.testing.assert_allclose(xyah, [[20.0, 40.0, 0.5, 40.0]])
    np.testing.assert_allclose(xyah_to_xyxy(xyah), boxes)
