"""`segtrack track --geometry`: road geometry wired into the tracking run (files, summary, errors)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from segtrack.cli import main
from segtrack.data import read_mots_txt
from segtrack.geometry.calib import read_calib
from segtrack.geometry.config import GeometryConfig
from segtrack.geometry.errors import GeometryFileError
from segtrack.geometry.evaluate import CLASS_OF_ID, distance_records
from segtrack.geometry.sequence import load_sequence_geometry
from segtrack.geometry.stage import GeometryStage
from segtrack.inference.runner import GeometryOptions, geometry_frame, track_source
from segtrack.inference import OutputOptions
from segtrack.pipeline import LoadedNetwork, StreamOptions
from segtrack.tracking import TrackedObject

from conftest import KITTI_MOTS, SHARED_DATA
from test_inference_runner import LOW_TRACKER, BrightBlobNet, FakeConfig, save_checkpoint, tiny_config

TRACKING = SHARED_DATA / "kitti_tracking"
SEQ = "0014"


@pytest.fixture(scope="module")
def calib_dir() -> Path:
    if not (TRACKING / "calib" / f"{SEQ}.yaml").is_file():
        pytest.skip(f"KITTI tracking calibration not found under {TRACKING} (set SEGTRACK_SHARED_DATA)")
    return TRACKING / "calib"


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def car_box(camera, z: float) -> tuple[int, int, int, int]:
    """x1, y1, x2, y2 of a 1.6 m wide, 1.5 m high car standing on the road ``z`` metres ahead."""
    bottom = camera.cy + camera.fy * 1.65 / z
    top = bottom - camera.fy * 1.5 / z
    half = camera.fx * 0.8 / z
    return int(camera.cx - half), int(top), int(camera.cx + half), int(bottom)


def write_approaching_car(folder: Path, camera, depths: list[float]) -> Path:
    """Frames at the calibrated size: a bright car-sized box closing in along the ego lane."""
    folder.mkdir(parents=True)
    for i, z in enumerate(depths):
        img = np.full((camera.height, camera.width, 3), 30, np.uint8)
        x1, y1, x2, y2 = car_box(camera, z)
        img[y1:y2, x1:x2] = 230
        assert cv2.imwrite(str(folder / f"{i:06d}.png"), img)
    return folder


class MustNotLoad:
    """A network source whose loading fails the test: the checks must come first."""

    path = None

    def load(self):
        raise AssertionError("the network was loaded before the geometry inputs were checked")


def test_geometry_run_writes_warnings_and_summary(tmp_path: Path, calib_dir: Path) -> None:
    camera = read_calib(calib_dir / f"{SEQ}.yaml")
    depths = [20.0 - 1.0 * i for i in range(12)]  # 10 m/s closing at 10 fps
    seq = write_approaching_car(tmp_path / "image_02" / SEQ, camera, depths)
    out = tmp_path / "out"
    summary = track_source(
        LoadedNetwork(BrightBlobNet(), FakeConfig(min_size=74, max_size=245)), seq, OutputOptions(out),
        StreamOptions(window=4, keep=4), LOW_TRACKER, progress=False,
        geometry=GeometryOptions(calib_dir, TRACKING / "poses"),
    )
    s = summary["sequences"][SEQ]
    assert s["outputs"]["warnings"] == f"{SEQ}_warnings.json"
    assert set(s["geometry"]) == {"calib", "poses", "right_source", "closest_distance", "warning_events"}
    assert s["geometry"]["calib"] == str(calib_dir / f"{SEQ}.yaml")
    assert s["geometry"]["poses"] == str(TRACKING / "poses" / f"{SEQ}.txt")
    # One track. The distance is that of the box centre, contact_offset (1.5 m) behind the lowest
    # pixel drawn at the last frame's 9 m, give or take the masks' trip through the 1/5 input size.
    assert list(s["geometry"]["closest_distance"]) == ["1"]
    assert s["geometry"]["closest_distance"]["1"] == pytest.approx(depths[-1] + 1.5, abs=0.3)
    # a car closing at 10 m/s in the ego lane from 20 m: it enters the region of interest, its
    # distance keeps dropping, and the time to collision falls under 2.5 s; one event each
    assert s["geometry"]["warning_events"] == {"deceleration": 1, "roi_entry": 1, "ttc": 1}
    warnings = json.loads((out / f"{SEQ}_warnings.json").read_text())
    assert warnings["sequence"] == SEQ and warnings["warnings"] and {w["track_id"] for w in warnings["warnings"]} == {1}
    assert json.loads((out / "summary.json").read_text()) == json.loads(json.dumps(summary))
    # The overlay video: no red before the first warning (frame 2), the red warning box around
    # the car in the last frame (BGR when decoded).
    cap = cv2.VideoCapture(str(out / f"{SEQ}_overlay.mp4"))
    red = []
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        b, g, r = (bgr[..., k].astype(int) for k in range(3))
        red.append((r > 150) & (g < 100) & (b < 100))
    cap.release()
    assert len(red) == len(depths)
    assert not red[0].any() and not red[1].any()
    x1, y1, x2, y2 = car_box(camera, depths[-1])
    assert red[-1][y2 - 3 : y2 + 3, x1:x2].any(axis=0).mean() > 0.9  # the box's bottom edge
    assert red[-1][y1:y2, x1 - 3 : x1 + 3].any(axis=1).mean() > 0.9  # and its left edge


def test_without_geometry_nothing_new(tmp_path: Path, calib_dir: Path) -> None:
    camera = read_calib(calib_dir / f"{SEQ}.yaml")
    seq = write_approaching_car(tmp_path / "image_02" / SEQ, camera, [15.0, 14.0, 13.0])
    summary = track_source(
        LoadedNetwork(BrightBlobNet(), FakeConfig(min_size=74, max_size=245)), seq, OutputOptions(tmp_path / "out", video=False),
        StreamOptions(window=3), LOW_TRACKER, progress=False,
    )
    assert "geometry" not in summary["sequences"][SEQ] and "warnings" not in summary["sequences"][SEQ]["outputs"]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [".segtrack-output", f"{SEQ}.txt", "run.seqmap", "summary.json"]


def test_cli_tiny_network_with_geometry(tmp_path: Path, calib_dir: Path) -> None:
    camera = read_calib(calib_dir / f"{SEQ}.yaml")
    ckpt = save_checkpoint(tmp_path / "tiny.ckpt", tiny_config())
    seq = write_approaching_car(tmp_path / "image_02" / SEQ, camera, [15.0, 14.0, 13.0, 12.0])
    out = tmp_path / "out"
    config = tmp_path / "geometry.yaml"
    config.write_text("estimator: ground\n")
    rc = main(["track", "--checkpoint", str(ckpt), "--source", str(seq), "--out", str(out), "--window", "4", "--quiet",
               "--geometry", str(calib_dir / f"{SEQ}.yaml"), "--geometry-config", str(config)])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    geo = summary["sequences"][SEQ]["geometry"]
    assert geo["poses"] is None and set(geo) == {"calib", "poses", "right_source", "closest_distance", "warning_events"}
    # an untrained network may track nothing: the file is there either way, listing what it found
    warnings = json.loads((out / f"{SEQ}_warnings.json").read_text())
    assert warnings["sequence"] == SEQ and isinstance(warnings["warnings"], list)
    assert len(geo["closest_distance"]) <= summary["tracks"]["car"] + summary["tracks"]["pedestrian"]


def test_missing_calib_in_folder_stops_before_the_network(tmp_path: Path, calib_dir: Path) -> None:
    folder = tmp_path / "calib"
    folder.mkdir()
    (folder / "0000.yaml").write_text((calib_dir / "0000.yaml").read_text())
    seq = write_approaching_car(tmp_path / "image_02" / SEQ, read_calib(calib_dir / f"{SEQ}.yaml"), [15.0])
    with pytest.raises(FileNotFoundError, match=rf"{folder}: no calibration for sequence {SEQ} .*expected {SEQ}\.yaml"):
        track_source(MustNotLoad(), seq, OutputOptions(tmp_path / "out"), progress=False, geometry=GeometryOptions(folder))
    with pytest.raises(FileNotFoundError, match=rf"{folder}: no pose file for sequence {SEQ}"):
        track_source(MustNotLoad(), seq, OutputOptions(tmp_path / "out"), progress=False,
                     geometry=GeometryOptions(calib_dir, poses=folder))
    assert not (tmp_path / "out").exists()


def test_bad_calib_and_config_files_stop_before_the_network(tmp_path: Path, calib_dir: Path) -> None:
    seq = write_approaching_car(tmp_path / "seq", read_calib(calib_dir / f"{SEQ}.yaml"), [15.0])
    bad = tmp_path / "bad.yaml"
    bad.write_text((calib_dir / f"{SEQ}.yaml").read_text().replace("Camera.fx: 707.0493", "Camera.fx: -3"))
    with pytest.raises(GeometryFileError, match=rf"{bad}: Camera.fx: expected a positive number"):
        track_source(MustNotLoad(), seq, OutputOptions(tmp_path / "out"), progress=False, geometry=GeometryOptions(bad))
    config = tmp_path / "geo.yaml"
    config.write_text("estimator: lidar\n")
    with pytest.raises(ValueError, match=r"geo.yaml.*estimator"):
        track_source(MustNotLoad(), seq, OutputOptions(tmp_path / "out"), progress=False,
                     geometry=GeometryOptions(calib_dir / f"{SEQ}.yaml", config=config))
    with pytest.raises(FileNotFoundError, match="nowhere.yaml: calibration file not found"):
        track_source(MustNotLoad(), seq, OutputOptions(tmp_path / "out"), progress=False,
                     geometry=GeometryOptions(tmp_path / "nowhere.yaml"))
    assert not (tmp_path / "out").exists()


def test_frame_size_mismatch_names_the_calib_and_both_sizes(tmp_path: Path, calib_dir: Path, capsys: pytest.CaptureFixture) -> None:
    seq = tmp_path / "small"
    seq.mkdir()
    for i in range(3):
        img = np.full((60, 90, 3), 30, np.uint8)
        img[20:36, 10 + 3 * i : 26 + 3 * i] = 230
        assert cv2.imwrite(str(seq / f"{i:06d}.png"), img)
    calib = calib_dir / f"{SEQ}.yaml"
    with pytest.raises(ValueError, match=rf"{calib}: the calibration is for 1224x370 images but the frames of .*small are 90x60"):
        track_source(LoadedNetwork(BrightBlobNet(), FakeConfig()), seq, OutputOptions(tmp_path / "out"), StreamOptions(window=3),
                     LOW_TRACKER, progress=False, geometry=GeometryOptions(calib))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["small"]  # no half-written output folder
    rc = main(["track", "--checkpoint", str(tmp_path / "x.ckpt"), "--source", str(seq), "--out", str(tmp_path / "out"),
               "--poses", str(TRACKING / "poses")])
    assert rc == 2 and "--poses needs --geometry CALIB" in capsys.readouterr().err
    rc = main(["track", "--method", "classic", "--source", str(seq), "--out", str(tmp_path / "out"), "--geometry", str(calib)])
    assert rc == 2 and "--method classic takes no --geometry" in capsys.readouterr().err


def test_too_few_poses_names_the_pose_file(tmp_path: Path, calib_dir: Path) -> None:
    camera = read_calib(calib_dir / f"{SEQ}.yaml")
    seq = write_approaching_car(tmp_path / "seq", camera, [15.0, 14.0, 13.0])
    poses = tmp_path / "short.txt"
    poses.write_text("".join((TRACKING / "poses" / f"{SEQ}.txt").read_text().splitlines(keepends=True)[:2]))
    with pytest.raises(ValueError, match=rf"{poses}: 2 poses \(one per frame\) but .*seq has a frame 2"):
        track_source(LoadedNetwork(BrightBlobNet(), FakeConfig(min_size=74, max_size=245)), seq, OutputOptions(tmp_path / "out"),
                     StreamOptions(window=3), LOW_TRACKER, progress=False,
                     geometry=GeometryOptions(calib_dir / f"{SEQ}.yaml", poses=poses))
    assert not (tmp_path / "out").exists()


def write_stereo_pair(left_dir: Path, right_dir: Path, camera, frames: int, box_disparity: int) -> tuple[int, int, int, int]:
    """Textured pairs at the calibrated size: a dark road-like background at disparity 12 and a
    bright car-sized box at ``box_disparity`` (a scene point at left column x is at x - d in the
    right image). Returns the box."""
    rng = np.random.default_rng(0)
    h, w = camera.height, camera.width
    background = cv2.GaussianBlur(rng.integers(0, 110, (h, w + 64)).astype(np.uint8), (3, 3), 0)
    texture = cv2.GaussianBlur(rng.integers(150, 256, (h, w + 64)).astype(np.uint8), (3, 3), 0)
    x1, y1, x2, y2 = car_box(camera, 10.0)
    box = np.zeros((h, w), bool)
    box[y1:y2, x1:x2] = True
    left = np.where(box, texture[:, :w], background[:, :w])
    right = np.empty_like(left)
    cols = np.arange(w)
    for y in range(h):
        from_box = box[y, np.clip(cols + box_disparity, 0, w - 1)] & (cols + box_disparity < w)
        right[y] = np.where(from_box, texture[y, np.clip(cols + box_disparity, 0, w + 63)], background[y, cols + 12])
    for folder, image in ((left_dir, left), (right_dir, right)):
        folder.mkdir(parents=True)
        for i in range(frames):
            assert cv2.imwrite(str(folder / f"{i:06d}.png"), cv2.cvtColor(image, cv2.COLOR_GRAY2BGR))
    return x1, y1, x2, y2


def test_right_source_gives_stereo_depth(tmp_path: Path, calib_dir: Path) -> None:
    camera = read_calib(calib_dir / f"{SEQ}.yaml")
    root = tmp_path / "ds"
    write_stereo_pair(root / "image_02" / SEQ, root / "image_03" / SEQ, camera, 4, box_disparity=40)
    net = LoadedNetwork(BrightBlobNet(), FakeConfig(min_size=74, max_size=245))
    runs = {}
    for name, right in (("mono", None), ("stereo", root)):
        summary = track_source(net, root, OutputOptions(tmp_path / name, video=False), StreamOptions(window=4), LOW_TRACKER,
                               progress=False, geometry=GeometryOptions(calib_dir, right=right))
        runs[name] = summary["sequences"][SEQ]["geometry"]
    assert runs["stereo"]["right_source"] == str(root / "image_03" / SEQ) and runs["mono"]["right_source"] is None
    # stereo: fx * baseline / 40 px = 379.78 / 40 = 9.49 m; the box's size alone says about 11.5 m
    assert runs["stereo"]["closest_distance"]["1"] == pytest.approx(camera.fx * camera.baseline / 40, rel=0.02)
    assert runs["mono"]["closest_distance"]["1"] > 10.5


def test_right_source_errors(tmp_path: Path, calib_dir: Path) -> None:
    camera = read_calib(calib_dir / f"{SEQ}.yaml")
    root = tmp_path / "ds"
    write_approaching_car(root / "image_02" / SEQ, camera, [15.0, 14.0])
    (root / "image_03").mkdir()
    with pytest.raises(FileNotFoundError, match=rf"image_03: no right images for sequence {SEQ}"):
        track_source(MustNotLoad(), root, OutputOptions(tmp_path / "out"), progress=False,
                     geometry=GeometryOptions(calib_dir, right=root))
    mono = tmp_path / "mono.yaml"
    mono.write_text((calib_dir / f"{SEQ}.yaml").read_text().replace("Camera.bf: 379.7842", ""))
    right = write_approaching_car(tmp_path / "right", camera, [15.0, 14.0])
    with pytest.raises(ValueError, match=rf"{mono}: Camera.bf: missing; --right-source needs the stereo baseline"):
        track_source(MustNotLoad(), root / "image_02" / SEQ, OutputOptions(tmp_path / "out"), progress=False,
                     geometry=GeometryOptions(mono, right=right))
    small = tmp_path / "small"
    small.mkdir()
    for i in range(2):
        assert cv2.imwrite(str(small / f"{i:06d}.png"), np.zeros((60, 90, 3), np.uint8))
    with pytest.raises(ValueError, match=r"small: right frame 0 is 90x60 but the left one is 1224x370"):
        track_source(LoadedNetwork(BrightBlobNet(), FakeConfig(min_size=74, max_size=245)), root / "image_02" / SEQ,
                     OutputOptions(tmp_path / "out"), StreamOptions(window=2), LOW_TRACKER, progress=False,
                     geometry=GeometryOptions(calib_dir / f"{SEQ}.yaml", right=small))
    assert not (tmp_path / "out").exists()


def test_geometry_frame_on_real_tracked_objects() -> None:
    """Real KITTI MOTS masks of 0014 as tracker output: the per-frame helper gives the
    evaluation's smoothed distances, as the stage fed directly does."""
    if not (KITTI_MOTS / "instances_txt").is_dir() or not (TRACKING / "calib").is_dir():
        pytest.skip(f"KITTI MOTS / tracking data not found under {SHARED_DATA} (set SEGTRACK_SHARED_DATA)")
    mots = read_mots_txt(KITTI_MOTS / "instances_txt" / f"{SEQ}.txt", validate=False)
    mots.frames = {f: objs for f, objs in mots.frames.items() if f < 30}
    geo = load_sequence_geometry(TRACKING, SEQ)
    config = GeometryConfig()
    expected = {(r.frame, r.obj_id): r.estimates["fused_smoothed"] for r in distance_records(mots, geo, config)}
    stage = GeometryStage(config, geo.camera, poses=geo.poses)
    got = {}
    for frame in sorted(mots.frames):
        tracked = [
            TrackedObject(o.obj_id, o.class_id, 1.0, o.decode().astype(bool), np.zeros(4, np.float32))
            for o in mots.frames[frame] if o.class_id in CLASS_OF_ID
        ]
        objects, masks, ids = geometry_frame(stage, frame, tracked, (geo.camera.height, geo.camera.width))
        assert masks.shape == (len(tracked), geo.camera.height, geo.camera.width) and ids == [o.track_id for o in tracked]
        for g in objects:
            assert g.class_name == CLASS_OF_ID[next(o.class_id for o in tracked if o.track_id == g.track_id)]
            assert g.world is not None
            got[frame, g.track_id] = g.distance
    assert len(got) > 20
    common = sorted(set(got) & set(expected))
    assert len(common) == len(got)
    assert np.allclose([got[k] for k in common], [expected[k] for k in common])
    summary = stage.summary()
    assert set(summary["closest_distance"]) == {str(tid) for _, tid in got}
