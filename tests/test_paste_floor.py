"""The tracker's score floor inside the network and the streaming loop.

Detections scoring below the floor are left out after NMS (``TrackRoIHeads.min_output_score``),
so no mask head, association vector, paste or resize runs for them. What is kept must be exactly,
bit for bit, what the full run returns above the floor, so the tracks cannot change. Inputs: the
first frames of the real video at a small size, a small untrained network (its scores spread
around 1/3, so the median score splits the detections in two).
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from bench_module import load_bench
import torch
import yaml

from segtrack.inference.sources import VideoSource
from segtrack.models import TINY, build_model
from segtrack.pipeline import frame_detections, stream_detections
from segtrack.pipeline.streaming import check_min_score, network_score_floor
from segtrack.tracking import Tracker, TrackerConfig

T, H, W = 4, 64, 96
KEYS = ("boxes", "labels", "scores", "masks", "embeddings")


def _frames(video: Path, count: int) -> list:
    return list(itertools.islice(iter(VideoSource(video)), count))


def _window(video: Path) -> torch.Tensor:
    small = [cv2.resize(f.image, (W, H), interpolation=cv2.INTER_AREA) for f in _frames(video, T)]
    return torch.from_numpy(np.stack(small)).permute(0, 3, 1, 2).float().div_(255.0)


def _model(**overrides) -> torch.nn.Module:
    torch.manual_seed(0)
    return build_model(TINY.replace(detections_per_img=20, rpn_post_nms_top_n_test=40, **overrides)).eval()


def _median_score(dets: list[dict[str, torch.Tensor]]) -> float:
    return float(torch.cat([d["scores"] for d in dets]).median())


@pytest.mark.parametrize(
    "overrides",
    [
        dict(),
        dict(temporal="bilstm", association_source="roi"),
        dict(layout="fpn", association_source="mask"),
        dict(layout="fpn", association_source="mask", mask_image_detail=True, mask_resolution=56),
    ],
    ids=["c4", "c4-bilstm-roi", "fpn-mask", "fpn-detail-56"],
)
def test_network_floor_returns_exactly_the_detections_above_it(car_video: Path, overrides: dict) -> None:
    model = _model(**overrides)
    images = _window(car_video)
    assert model.roi_heads.min_output_score == 0.0  # the default returns every detection
    with torch.inference_mode():
        full, full_state = model.stream(images, [], T)
        floor = _median_score(full)
        model.roi_heads.min_output_score = floor
        part, part_state = model.stream(images, [], T)
    kept = dropped = 0
    for f, p in zip(full, part):
        keep = f["scores"].float() >= floor
        kept += int(keep.sum())
        dropped += int((~keep).sum())
        for key in KEYS:
            assert torch.equal(f[key][keep], p[key]), key
    assert kept > 0 and dropped > 0  # the floor did split the detections
    assert all(torch.equal(a, b) for a, b in zip(full_state, part_state))  # the state is not the heads'


def test_scripted_network_takes_the_floor_as_an_attribute(car_video: Path) -> None:
    model = _model(layout="fpn", association_source="mask")
    scripted = torch.jit.script(model)
    images = _window(car_video)
    with torch.inference_mode():
        full, _ = model.stream(images, [], T)
        floor = _median_score(full)
        scripted.roi_heads.min_output_score = floor
        part, _ = scripted.stream(images, [], T)
    for f, p in zip(full, part):
        keep = f["scores"].float() >= floor
        assert p["scores"].shape[0] == int(keep.sum())
        for key in KEYS:
            assert torch.allclose(f[key][keep].double(), p[key].double(), atol=1e-4), key


def test_stream_detections_with_the_floor_gives_the_same_tracks(car_video: Path) -> None:
    model = _model(layout="fpn", association_source="mask")
    cfg = TINY.replace(layout="fpn", association_source="mask")
    frames = _frames(car_video, 6)
    full = [d for _, d in stream_detections(model, cfg, frames, 3, 3, 0, input_size=(H, W))]
    floor = float(np.median(np.concatenate([d.scores for d in full])))
    part = []
    for _, dets in stream_detections(model, cfg, frames, 3, 3, 0, input_size=(H, W), min_score=floor):
        assert model.roi_heads.min_output_score == floor  # the network itself leaves them out
        part.append(dets)
    assert model.roi_heads.min_output_score == 0.0  # restored once the stream ended
    assert len(part) == len(full) == 6
    for f, p in zip(full, part):
        keep = f.scores >= floor
        np.testing.assert_array_equal(f.boxes[keep], p.boxes)
        np.testing.assert_array_equal(f.scores[keep], p.scores)
        np.testing.assert_array_equal(f.labels[keep], p.labels)
        np.testing.assert_array_equal(f.embeddings[keep], p.embeddings)
        assert [m.tobytes() for m, k in zip(f.masks, keep) if k] == [m.tobytes() for m in p.masks]
    assert sum(len(p) for p in part) < sum(len(f) for f in full)
    # a tracker whose lowest threshold is the floor sees no difference
    options = {"score_threshold": floor, "min_mask_area": 1, "max_embedding_distance": 1000.0}
    config = TrackerConfig.from_dict({"classes": {"car": options, "pedestrian": options}})
    a, b = Tracker(config), Tracker(config)
    tracked = 0
    for f, p in zip(full, part):
        out_a, out_b = a.update(f), b.update(p)
        assert [(o.track_id, o.class_id, o.score, o.mask.tobytes()) for o in out_a] == [
            (o.track_id, o.class_id, o.score, o.mask.tobytes()) for o in out_b]
        tracked += len(out_a)
    assert tracked > 0


def test_frame_detections_floor_alone_for_networks_without_the_attribute() -> None:
    # an exported wrapper has no roi_heads: frame_detections leaves the detections out by itself
    torch.manual_seed(0)
    n = 5
    det = {
        "boxes": torch.tensor([[1.0, 1.0, 4.0, 3.0]] * n),
        "labels": torch.tensor([1, 2, 1, 2, 1]),
        "scores": torch.tensor([0.9, 0.2, 0.5, 0.49999, 0.7]),
        "masks": torch.rand(n, 1, 4, 6),
        "embeddings": torch.rand(n, 8),
    }
    full = frame_detections(det, (8, 12), (4, 6), 0.5, 8)
    part = frame_detections(det, (8, 12), (4, 6), 0.5, 8, min_score=0.5)
    keep = np.array([True, False, True, False, True])
    np.testing.assert_array_equal(full.scores[keep], part.scores)
    np.testing.assert_array_equal(full.embeddings[keep], part.embeddings)
    assert [m.tobytes() for m, k in zip(full.masks, keep) if k] == [m.tobytes() for m in part.masks]
    none = frame_detections(det, (8, 12), (4, 6), 0.5, 8, min_score=0.95)
    assert len(none) == 0 and none.embedding_dim == 8
    with network_score_floor(torch.nn.Linear(2, 2), 0.5):  # nothing to set: no error
        pass


@pytest.mark.parametrize("bad", [-0.1, 1.5, float("nan")])
def test_min_score_outside_zero_one_is_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="min_score must be a score in"):
        check_min_score(bad)


def test_stage_profile_floor_column_reaches_the_network(car_video: Path, capsys: pytest.CaptureFixture[str]) -> None:
    stage_profile = load_bench("stage_profile")
    argv = ["--config", "cfg9", "--height", "64", "--width", "128", "--window", "2", "--reps", "1", "--warmup", "0",
            "--rois", "4", "--detections", "4", "--video", str(car_video), "--score-floor", "1.0", "--json"]
    assert stage_profile.main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    assert list(result["configs"]) == ["cfg9", "cfg9@1"]
    # no softmax score reaches 1.0: the floor column's network returned nothing, the other everything
    assert result["detections_kept_per_frame"] == {"cfg9": 4.0, "cfg9@1": 0.0}
    assert result["objects_written"]["cfg9@1"] == 0 and result["objects_written"]["cfg9"] > 0


def test_layout_study_configs_change_only_layout_seed_and_paths(tmp_path: Path) -> None:
    layout_study = load_bench("layout_study")
    base_path = Path(__file__).resolve().parents[1] / "configs" / "replay_cpu.yaml"
    base = yaml.safe_load(base_path.read_text())
    assert layout_study.main(["configs", "--out", str(tmp_path), "--layouts", "fpn", "--seeds", "1",
                              "--score-threshold", "0.5"]) == 0
    cfg = yaml.safe_load((tmp_path / "replay_fpn_s1.yaml").read_text())
    assert (cfg["seed_everything"], cfg["run_name"]) == (1, "replay-fpn-s1")
    assert cfg["model"]["init_args"]["network"] == {**base["model"]["init_args"]["network"], "layout": "fpn"}
    replay = cfg["data"]["init_args"]["generate_replay"]
    assert Path(replay["annotations_dir"]).is_absolute() and Path(replay["annotations_dir"]).is_dir()
    assert Path(cfg["model"]["init_args"]["tracker_config"]).is_file()
    assert cfg["trainer"] == base["trainer"] and cfg["data"]["init_args"]["window"] == base["data"]["init_args"]["window"]
    tracker = yaml.safe_load((tmp_path / "tracker_fixed.yaml").read_text())
    assert {c["score_threshold"] for c in tracker["classes"].values()} == {0.5}
    with pytest.raises(SystemExit, match="exist \\(pass --overwrite"):
        layout_study.main(["configs", "--out", str(tmp_path), "--layouts", "fpn", "--seeds", "1"])
