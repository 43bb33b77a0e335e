"""The tracker on oracle detections from real KITTI MOTS ground truth (bench/oracle_tracking.py)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from bench_module import load_bench
from pycocotools import mask as mask_utils

from segtrack.data import MotsSequence, read_mots_txt
from segtrack.metrics import evaluate
from segtrack.tracking import TrackerConfig

FRAMES = 40


def _bench():
    return load_bench("oracle_tracking")


@pytest.fixture(scope="module")
def gt_0014(kitti_mots_dir: Path) -> MotsSequence:
    seq = read_mots_txt(kitti_mots_dir / "instances_txt" / "0014.txt", name="0014")
    return MotsSequence(name="0014", frames={t: objs for t, objs in seq.frames.items() if t < FRAMES})


def _score(bench, gt: MotsSequence, noise, config: TrackerConfig, seed: int = 3) -> dict:
    frames = bench.make_oracle_detections(gt, FRAMES, noise, seed=seed)
    height, width = gt.image_size
    result, seconds = bench.run_tracker(config, gt.name, frames, height, width)
    assert seconds > 0
    return evaluate({gt.name: gt}, {gt.name: result}, {gt.name: FRAMES})


def test_perfect_detections_score_100(gt_0014: MotsSequence) -> None:
    bench = _bench()
    report = _score(bench, gt_0014, bench.Noise(0.0, 0.0, 0.0, 0.0), TrackerConfig())
    for cls in ("car", "pedestrian"):
        assert report[cls]["sMOTSA"] == pytest.approx(100.0)
        assert report[cls]["IDS"] == 0


def test_keep_alive_bridges_dropped_detections(gt_0014: MotsSequence) -> None:
    bench = _bench()
    noise = bench.Noise(drop=0.3, morph=0.0, embedding=0.0, fp=0.0)
    kept = _score(bench, gt_0014, noise, TrackerConfig())
    forgetful = TrackerConfig()
    forgetful.classes = {cid: dataclasses.replace(cc, keep_alive=0) for cid, cc in forgetful.classes.items()}
    lost = _score(bench, gt_0014, noise, forgetful)
    assert kept["car"]["IDS"] == 0
    assert lost["car"]["IDS"] > 0  # every gap starts a new id
    assert kept["car"]["sMOTSA"] > lost["car"]["sMOTSA"]


def test_crops_from_the_rle_and_both_clocks_give_the_same_tracks(gt_0014: MotsSequence) -> None:
    bench = _bench()
    frames = bench.make_oracle_detections(gt_0014, FRAMES, bench.Noise(0.1, 0.5, 0.7, 1.0), seed=5)
    height, width = gt_0014.image_size
    for frame in frames[:5]:
        dets = frame.decode(height, width)
        full = mask_utils.decode(frame.rles).transpose(2, 0, 1).astype(bool)
        np.testing.assert_array_equal(dets.masks, full)
    wall, wall_s = bench.run_tracker(TrackerConfig(), "0014", frames, height, width, clock="wall")
    cpu, cpu_s = bench.run_tracker(TrackerConfig(), "0014", frames, height, width, clock="cpu")
    assert wall_s > 0 and cpu_s > 0
    lines = [(o.frame, o.obj_id, o.class_id, o.rle) for o in wall.objects()]
    assert len(lines) > 100 and lines == [(o.frame, o.obj_id, o.class_id, o.rle) for o in cpu.objects()]
