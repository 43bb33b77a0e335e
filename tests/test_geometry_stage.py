"""The per-frame geometry stage: same distances as the evaluation on real masks, stereo, poses, drawing."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from segtrack.data import read_mots_txt
from segtrack.geometry.calib import CameraIntrinsics
from segtrack.geometry.config import GeometryConfig
from segtrack.geometry.draw import WARNING_COLOUR, draw_geometry
from segtrack.geometry.evaluate import CLASS_OF_ID, distance_records
from segtrack.geometry.sequence import load_sequence_geometry
from segtrack.geometry.stage import GeometryStage, ObjectGeometry
from segtrack.geometry.stereo import StereoMatcher

from conftest import KITTI_MOTS, SHARED_DATA
from test_geometry_stereo import BASELINE, FX, _render_pair


def test_stage_matches_the_evaluation_on_real_masks(tmp_path: Path) -> None:
    if not (KITTI_MOTS / "instances_txt").is_dir() or not (SHARED_DATA / "kitti_tracking" / "calib").is_dir():
        pytest.skip(f"KITTI MOTS / tracking data not found under {SHARED_DATA} (set SEGTRACK_SHARED_DATA)")
    mots = read_mots_txt(KITTI_MOTS / "instances_txt" / "0014.txt", validate=False)
    mots.frames = {f: objs for f, objs in mots.frames.items() if f < 40}
    geo = load_sequence_geometry(SHARED_DATA / "kitti_tracking", "0014")
    config = GeometryConfig()
    expected = {(r.frame, r.obj_id): r.estimates["fused_smoothed"] for r in distance_records(mots, geo, config)}
    stage = GeometryStage(config, geo.camera, poses=geo.poses)
    got = {}
    for frame in sorted(mots.frames):
        objs = [o for o in mots.frames[frame] if o.class_id in CLASS_OF_ID]
        if not objs:
            continue
        masks = np.stack([o.decode().astype(bool) for o in objs])
        for g in stage.process(frame, [o.obj_id for o in objs], [CLASS_OF_ID[o.class_id] for o in objs], masks):
            got[frame, g.track_id] = g
            assert g.world is not None and g.source == "fused"
    assert set(expected) <= set(got) and len(expected) > 100
    for key, z in expected.items():
        assert got[key].distance == pytest.approx(z, rel=1e-12)
    # World position of frame 0 is the camera point itself (the first pose is the identity).
    first = [g for (f, _), g in got.items() if f == 0]
    assert all(g.world == pytest.approx((g.lateral, config.camera_height, g.distance)) for g in first)
    stage.write_warnings(tmp_path / "warnings.json", "0014")
    assert json.loads((tmp_path / "warnings.json").read_text())["sequence"] == "0014"
    assert set(stage.summary()) == {"closest_distance", "warning_events"}
    size = f"{geo.camera.width}x{geo.camera.height}"  # 1224x370 for sequence 0014
    with pytest.raises(ValueError, match=rf"frame 0: masks are 10x8 but the calibration is for {size} images"):
        stage.process(0, [1], ["car"], np.ones((1, 8, 10), bool))


def test_stage_uses_stereo_where_the_mask_has_disparity() -> None:
    left, right, _, box = _render_pair()
    camera = CameraIntrinsics(fx=FX, fy=FX, cx=160.0, cy=40.0, width=box.shape[1], height=box.shape[0], baseline=BASELINE)
    stage = GeometryStage(GeometryConfig(smooth=False), camera, stereo=StereoMatcher())
    (obj,) = stage.process(0, [3], ["car"], box[None], left, right)
    assert obj.source == "stereo" and obj.distance == pytest.approx(FX * BASELINE / 40.0, rel=0.01)
    with pytest.raises(ValueError, match="needs the left and right images"):
        stage.process(1, [3], ["car"], box[None])
    with pytest.raises(ValueError, match="no Camera.bf"):
        GeometryStage(GeometryConfig(), CameraIntrinsics(fx=FX, fy=FX, cx=1, cy=1, width=4, height=4), stereo=StereoMatcher())


def test_draw_marks_warned_objects_red() -> None:
    image = np.zeros((60, 100, 3), np.uint8)
    masks = np.zeros((2, 60, 100), bool)
    masks[0, 30:50, 10:40] = True
    masks[1, 30:50, 60:90] = True
    objects = [
        ObjectGeometry(1, "car", 12.3, 0.1, True, "fused", 4.0, None, ("ttc",)),
        ObjectGeometry(2, "car", 30.0, 3.0, True, "fused", 0.0, None, ()),
    ]
    draw_geometry(image, masks, objects, [1, 2])
    assert (image[40, 10] == WARNING_COLOUR).all()  # left edge of the warned box
    assert not (image[40, 60] == WARNING_COLOUR).all()  # the other box has no red frame
    assert image[20:30, 60:90].any()  # but a distance label
