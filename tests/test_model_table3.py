"""The Table-3 YAMLs build exactly `TABLE3_CONFIGS`, and the streaming they imply.

What a user trains with `train.py --config configs/kitti_mots/table3_cfgN.yaml` and what the
benchmarks build from `TABLE3_CONFIGS["cfgN"]` must be the same network, key for key: the speed
claims of bench/model_speed.py are about the shipped files.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from segtrack.models import TABLE3_CONFIGS, ModelConfig
from segtrack.pipeline import StreamSettings, default_keep

REPO = Path(__file__).resolve().parents[1]


def shipped(i: int) -> ModelConfig:
    data = yaml.safe_load((REPO / "configs" / "kitti_mots" / f"table3_cfg{i}.yaml").read_text())
    return ModelConfig.from_dict(data["model"]["init_args"]["network"])


@pytest.mark.parametrize("i", range(1, 10))
def test_yaml_network_equals_table3_config(i: int) -> None:
    built, table = shipped(i).to_dict(), TABLE3_CONFIGS[f"cfg{i}"].to_dict()
    assert {k: v for k, v in built.items() if table[k] != v} == {}


def test_track_rcnn_stays_c4_and_the_paper_family_uses_fpn_heads() -> None:
    cfg1 = TABLE3_CONFIGS["cfg1"]
    assert (cfg1.layout, cfg1.backbone_depth, cfg1.temporal, cfg1.association_source) == ("c4", 101, "conv3d", "roi")
    for i in range(2, 10):
        cfg = TABLE3_CONFIGS[f"cfg{i}"]
        assert (cfg.layout, cfg.backbone_depth) == ("fpn", 50), i
        if cfg.temporal in ("lstm", "bilstm"):
            assert cfg.temporal_hidden == 32, i
    # both ship the same test-time workload (proposals kept after the RPN's NMS, detections)
    counts = {(c.rpn_post_nms_top_n_test, c.detections_per_img) for c in TABLE3_CONFIGS.values()}
    assert counts == {(1000, 100)}


def test_streaming_overlap_of_the_shipped_configs() -> None:
    # cfg1's 3D convs see +-2 frames: 4 of 8 frames emitted, centred (each frame through the network twice)
    assert default_keep(TABLE3_CONFIGS["cfg1"], 8) == (4, 2)
    # the Bi-ConvLSTM configs stream without overlap: 8 of 8
    for name in ("cfg6", "cfg7", "cfg8", "cfg9"):
        assert default_keep(TABLE3_CONFIGS[name], 8) == (8, 0), name
        assert StreamSettings.resolve(TABLE3_CONFIGS[name]).keep == 8
    # an explicit overlap applies to any module; conv3d keeps its band centred
    assert default_keep(TABLE3_CONFIGS["cfg9"].replace(stream_overlap=3), 8) == (5, 0)
    assert default_keep(TABLE3_CONFIGS["cfg1"].replace(stream_overlap=2), 8) == (6, 1)
    assert default_keep(TABLE3_CONFIGS["cfg9"].replace(stream_overlap=20), 8) == (1, 0)


def test_demo_streams_without_overlap() -> None:
    # configs/demo.yaml, like cfg6-cfg9, sets stream_overlap 0: every frame passes the network once
    data = yaml.safe_load((REPO / "configs" / "demo.yaml").read_text())
    cfg = ModelConfig.from_dict(data["model"]["init_args"]["network"])
    window = data["data"]["init_args"]["window"]
    assert cfg.stream_overlap == 0
    assert default_keep(cfg, window) == (window, 0)
    # without the setting a Bi-ConvLSTM checkpoint keeps the old rule (T/2): old demo checkpoints stream as before
    assert default_keep(ModelConfig.from_dict({**data["model"]["init_args"]["network"], "stream_overlap": None}), window) == (window // 2, 0)


@pytest.mark.parametrize("bad", [-1, True])
def test_bad_stream_overlap_is_refused(bad: object) -> None:
    with pytest.raises(ValueError, match="stream_overlap"):
        ModelConfig(stream_overlap=bad)  # type: ignore[arg-type]
