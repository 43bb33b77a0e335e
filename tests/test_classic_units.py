"""Stages of the classic tracker on their own: config, EKF, JPDA, classification, region split."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from segtrack.classic import ClassicConfig, ClassicConfigError, PlaneEKF, jpda_weights
from segtrack.classic.blobs import Blob
from segtrack.classic.classify import classify_blob, long_axis_tilt
from segtrack.classic.tracker import split_region
from segtrack.data import CAR, PEDESTRIAN

REPO = Path(__file__).resolve().parents[1]


def test_shipped_config_is_the_defaults():
    assert ClassicConfig.from_yaml(REPO / "configs/classic/default.yaml").to_dict() == ClassicConfig().to_dict()


@pytest.mark.parametrize(
    "text,message",
    [
        ("tracker:\n  assocation: jpda\n", "tracker.assocation: unknown key"),
        ("tracker:\n  association: greedy\n", "tracker.association: expected one of ['hungarian', 'jpda']"),
        ("background:\n  mixtures: 2.5\n", "background.mixtures: expected an integer"),
        ("blobs: 3\n", "blobs: expected a mapping"),
        ("tracking: {}\n", "tracking: unknown section"),
        ("tracker:\n  n_init: [1\n", ": not valid YAML"),
    ],
)
def test_bad_config_names_file_and_key(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ClassicConfigError) as err:
        ClassicConfig.from_yaml(path)
    assert str(err.value).startswith(f"{path}: ")
    assert message in str(err.value)


def test_ekf_jacobian_matches_finite_differences_through_a_homography():
    homography = np.array([[1.2, 0.1, -5.0], [0.05, 2.0, 3.0], [0.0005, 0.004, 1.0]])
    ekf = PlaneEKF(homography)
    mean = np.array([40.0, 70.0, 1.0, -2.0])
    z, jac = ekf.measure(mean)
    # h is the inverse map of the homography: h(to_plane(z)) == z.
    assert np.allclose(ekf.measure(np.r_[ekf.to_plane_point(z), 0, 0])[0], z)
    eps = 1e-5
    numeric = np.zeros((2, 4))
    for k in range(4):
        step = np.zeros(4)
        step[k] = eps
        numeric[:, k] = (ekf.measure(mean + step)[0] - ekf.measure(mean - step)[0]) / (2 * eps)
    assert np.allclose(jac, numeric, atol=1e-7)


def test_ekf_constant_velocity_converges_on_the_image_plane():
    ekf = PlaneEKF(None, acceleration_std=0.1)
    mean, cov = ekf.initiate(np.array([10.0, 20.0]), 1.0, 10.0)
    for t in range(1, 20):
        mean, cov = ekf.predict(mean, cov)
        mean, cov = ekf.update(mean, cov, np.array([10.0 + 3 * t, 20.0 - t]), np.eye(2))
    assert np.allclose(mean[2:], [3.0, -1.0], atol=0.05)
    assert np.allclose(cov, cov.T) and np.all(np.linalg.eigvalsh(cov) > 0)


def test_jpda_single_target_is_pda():
    beta = jpda_weights(np.array([[0.02, 0.01]]), 0.9, 1e-3)
    # Events: miss (0.1), m0 (0.9*20), m1 (0.9*10).
    expected = np.array([0.1, 18.0, 9.0]) / 27.1
    assert np.allclose(beta, expected[None])


def test_jpda_two_targets_one_measurement_are_exclusive():
    beta = jpda_weights(np.array([[0.01], [0.01]]), 0.5, 1e-2)
    # Events: both miss (0.25), t0 takes it (0.5*0.5), t1 takes it (0.5*0.5); never both.
    assert np.allclose(beta, [[2 / 3, 1 / 3], [2 / 3, 1 / 3]])
    assert np.allclose(beta.sum(axis=1), 1.0)
    assert np.allclose(jpda_weights(np.zeros((2, 0)), 0.9, 1e-3), [[1.0], [1.0]])


def _blob(w: float, h: float, angle: float, area: int) -> Blob:
    return Blob(mask=np.zeros((1, 1), bool), box=np.zeros(4, np.float32), area=area,
                center=np.zeros(2, np.float32), rect=((0.0, 0.0), (w, h), angle))


def test_classification_small_upright_elongated_is_a_pedestrian():
    cfg = ClassicConfig().classify
    frame = 128 * 256
    assert long_axis_tilt(((0, 0), (10.0, 30.0), 90.0))[1] == pytest.approx(90.0)  # side along the angle is the width
    assert classify_blob(_blob(30.0, 10.0, 90.0, 250), frame, cfg) == PEDESTRIAN  # long side vertical
    assert classify_blob(_blob(10.0, 30.0, 90.0, 250), frame, cfg) == CAR  # long side horizontal
    assert classify_blob(_blob(12.0, 14.0, 90.0, 150), frame, cfg) == CAR  # not elongated
    assert classify_blob(_blob(200.0, 60.0, 90.0, 9000), frame, cfg) == CAR  # upright but large (a car from above)


def test_split_region_follows_the_predicted_boxes_and_gives_overlaps_to_the_lower_box():
    mask = np.zeros((20, 40), bool)
    mask[5:15, 2:38] = True
    boxes = np.array([[0, 4, 22, 15], [18, 5, 40, 16]], np.float64)  # second reaches lower
    left, right = split_region(mask, boxes)
    assert not (left & right).any() and ((left | right) == mask).all()
    assert left[:, :18].sum() == mask[:, :18].sum() and right[:, 22:].sum() == mask[:, 22:].sum()
    assert right[:, 18:22].sum() == mask[:, 18:22].sum()  # inside both: the lower (nearer) box
