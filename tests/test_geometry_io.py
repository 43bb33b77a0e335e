"""Calibration, pose and label readers: the real KITTI tracking files, and bad files named by file and field."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from segtrack.geometry.calib import read_calib
from segtrack.geometry.config import GeometryConfig, GeometryConfigError
from segtrack.geometry.errors import GeometryFileError
from segtrack.geometry.labels import read_labels
from segtrack.geometry.poses import read_poses, to_camera, to_world

from conftest import REPO_ROOT, SHARED_DATA

KITTI_TRACKING = SHARED_DATA / "kitti_tracking"
CALIB_OK = "%YAML:1.0\nCamera.fx: 700.0\nCamera.fy: 700.0\nCamera.cx: 600.0\nCamera.cy: 180.0\nCamera.width: 1242\nCamera.height: 375\nCamera.bf: 378.0\n"


@pytest.fixture(scope="module")
def kitti_tracking() -> Path:
    if not (KITTI_TRACKING / "calib").is_dir():
        pytest.skip(f"KITTI tracking labels not found at {KITTI_TRACKING} (set SEGTRACK_SHARED_DATA)")
    return KITTI_TRACKING


def test_real_calib_poses_labels(kitti_tracking: Path) -> None:
    cam = read_calib(kitti_tracking / "calib" / "0000.yaml")
    assert (cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height) == (721.5377, 721.5377, 609.5593, 172.854, 1242, 375)
    assert cam.baseline == pytest.approx(387.5744 / 721.5377)
    poses = read_poses(kitti_tracking / "poses" / "0000.txt", num_frames=154)
    assert poses.shape == (154, 4, 4)
    np.testing.assert_array_equal(poses[0], np.eye(4))
    # The ego car drives about 66 m forward over sequence 0000 (last line of the file).
    assert poses[-1, 2, 3] == pytest.approx(66.1749496)
    assert len(read_poses(kitti_tracking / "poses" / "0019.txt")) == 1059
    labels = read_labels(kitti_tracking / "label_02" / "0000.txt")
    van = labels[(0, 0)]
    assert van.type == "Van" and van.location == (-4.552284, 1.858523, 13.410495) and van.size == (2.0, 1.823255, 4.433886)
    assert all(label.type != "DontCare" for label in labels.values())


def test_world_camera_round_trip() -> None:
    angle = 0.3
    pose = np.eye(4)
    pose[:3, :3] = [[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]]
    pose[:3, 3] = [1.0, -0.5, 20.0]
    points = np.array([[0.0, 1.65, 10.0], [-3.0, 1.0, 25.0]])
    world = to_world(points, pose)
    np.testing.assert_allclose(world[0], [10 * np.sin(angle) + 1.0, 1.15, 10 * np.cos(angle) + 20.0])
    np.testing.assert_allclose(to_camera(world, pose), points, atol=1e-12)


@pytest.mark.parametrize(
    "text, expected",
    [
        (CALIB_OK.replace("Camera.fy: 700.0\n", ""), "c.yaml: Camera.fy: missing; expected a number"),
        (CALIB_OK.replace("Camera.fx: 700.0", 'Camera.fx: "wide"'), "c.yaml: Camera.fx: expected a number, got 'wide'"),
        (CALIB_OK.replace("Camera.fx: 700.0", "Camera.fx: -7.0"), "c.yaml: Camera.fx: expected a positive number, got -7"),
        (CALIB_OK.replace("Camera.width: 1242", "Camera.width: 12.5"), "c.yaml: Camera.width: expected an integer pixel count"),
        ("not: [yaml", "c.yaml: <yaml>: not an OpenCV YAML file"),
    ],
)
def test_bad_calib_names_file_and_field(tmp_path: Path, text: str, expected: str) -> None:
    path = tmp_path / "c.yaml"
    path.write_text(text)
    with pytest.raises(GeometryFileError, match=expected.replace("(", r"\(").replace(")", r"\)")) as err:
        read_calib(path)
    assert str(path) in str(err.value)


def test_calib_without_baseline(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text(CALIB_OK.replace("Camera.bf: 378.0\n", ""))
    assert read_calib(path).baseline is None
    path.write_text(CALIB_OK)
    assert read_calib(path).baseline == pytest.approx(0.54)


IDENTITY = "1 0 0 0 0 1 0 0 0 0 1 0\n"


@pytest.mark.parametrize(
    "text, expected",
    [
        (IDENTITY + "1 0 0 0 0 1 0 0 0 0 1\n", r"p.txt:2: pose: expected 12 numbers"),
        (IDENTITY + "1 0 0 0 0 1 0 x 0 0 1 0\n", r"p.txt:2: pose\[1\]\[3\]: expected a number, got 'x'"),
        (IDENTITY + "2 0 0 0 0 1 0 0 0 0 1 0\n", r"p.txt:2: rotation: the 3x3 part is not a rotation"),
        (IDENTITY + "1 0 0 nan 0 1 0 0 0 0 1 0\n", r"p.txt:2: pose\[0\]\[3\]: expected a finite number"),
        ("", r"p.txt: pose: no poses in the file"),
    ],
)
def test_bad_poses_name_file_line_and_field(tmp_path: Path, text: str, expected: str) -> None:
    path = tmp_path / "p.txt"
    path.write_text(text)
    with pytest.raises(GeometryFileError, match=expected):
        read_poses(path)


def test_pose_count_must_match_frames(tmp_path: Path) -> None:
    path = tmp_path / "p.txt"
    path.write_text(IDENTITY * 3)
    with pytest.raises(GeometryFileError, match=r"p.txt: pose: expected 4 lines \(one per frame\), got 3"):
        read_poses(path, num_frames=4)


LABEL = "0 3 Car 0 0 -1.5 100 150 200 220 1.5 1.6 3.9 -2.0 1.7 15.0 -1.57\n"


@pytest.mark.parametrize(
    "text, expected",
    [
        (LABEL.replace(" -1.57", ""), r"l.txt:1: line: expected 17 columns"),
        (LABEL.replace("Car", "Bus"), r"l.txt:1: type: expected one of Car, .*got 'Bus'"),
        (LABEL.replace(" 15.0 ", " far "), r"l.txt:1: Z: expected a number, got 'far'"),
        (LABEL + LABEL, r"l.txt:2: track_id: track 3 appears twice in frame 0"),
    ],
)
def test_bad_labels_name_file_line_and_column(tmp_path: Path, text: str, expected: str) -> None:
    path = tmp_path / "l.txt"
    path.write_text(text)
    with pytest.raises(GeometryFileError, match=expected):
        read_labels(path)


def test_default_yaml_is_the_built_in_config() -> None:
    assert GeometryConfig.from_yaml(REPO_ROOT / "configs" / "geometry" / "default.yaml") == GeometryConfig()


@pytest.mark.parametrize(
    "text, expected",
    [
        ("camera_hieght: 1.6\n", r"g.yaml: camera_hieght: unknown key"),
        ("camera_height: -1\n", r"g.yaml: camera_height: expected a positive number"),
        ("classes: {car: {height: tall}}\n", r"g.yaml: classes.car.height: expected a finite number, got 'tall'"),
        ("classes: {bus: {}}\n", r"g.yaml: classes.bus: unknown class"),
        ("estimator: lidar\n", r"g.yaml: estimator: expected one of ground, height, fused"),
        ("smoothing: {fps: [1]}\n", r"g.yaml: smoothing.fps: expected a finite number"),
    ],
)
def test_bad_config_names_file_and_key(tmp_path: Path, text: str, expected: str) -> None:
    path = tmp_path / "g.yaml"
    path.write_text(text)
    with pytest.raises(GeometryConfigError, match=expected):
        GeometryConfig.from_yaml(path)
