"""Every training YAML in configs/ (not configs/tracker) builds and runs one step at tiny size.

The Table-3 configs keep their structure (depth, PONO stages, temporal module, association
source, layout, norm); only widths, image size and window length shrink, and the KITTI MOTS
placeholder root is pointed at a tiny procedural dataset.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
import yaml

from segtrack.models import TABLE3_CONFIGS
from segtrack.synth import generate_procedural
from segtrack.training.cli import SegTrackCLI

REPO = Path(__file__).resolve().parents[1]
# Folders of configs that are not training configs (tracker, road geometry, classic tracker).
NOT_TRAINING = {"tracker", "geometry", "classic"}
CONFIGS = sorted(p for p in (REPO / "configs").rglob("*.yaml") if not NOT_TRAINING & set(p.relative_to(REPO / "configs").parts))
STRUCTURE = ("backbone_depth", "pono_stages", "temporal", "temporal_layers", "temporal_weight", "association_source")


@pytest.fixture(scope="module")
def tiny_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return generate_procedural(tmp_path_factory.mktemp("cfgdata") / "proc", sequences=2, frames=4, height=64, width=96)


def tiny_overrides(root: Path, work: Path) -> list[str]:
    return [
        "--data.init_args.root", str(root),
        "--data.init_args.window", "2",
        "--data.init_args.num_workers", "0",
        "--data.init_args.generate_procedural", "null",
        "--model.init_args.network.base_width", "8",
        "--model.init_args.network.temporal_hidden", "8",
        "--model.init_args.network.mask_head_channels", "8",
        "--model.init_args.network.rpn_pre_nms_top_n_train", "50",
        "--model.init_args.network.rpn_post_nms_top_n_train", "20",
        "--model.init_args.network.rpn_pre_nms_top_n_test", "30",
        "--model.init_args.network.rpn_post_nms_top_n_test", "10",
        "--model.init_args.network.detections_per_img", "5",
        "--model.init_args.network.anchor_sizes", "[8, 16, 32, 64, 128]",
        "--model.init_args.pretrained_backbone", "null",
        "--model.init_args.tracker_config", str(REPO / "configs" / "tracker" / "default.yaml"),
        "--trainer.accelerator", "cpu",
        "--trainer.devices", "1",
        "--trainer.fast_dev_run", "1",
        "--checkpoint_root", str(work / "ckpt"),
        "--log_root", str(work / "logs"),
    ]


def test_every_config_is_found() -> None:
    names = {p.relative_to(REPO / "configs").as_posix() for p in CONFIGS}
    assert {f"kitti_mots/table3_cfg{i}.yaml" for i in range(1, 10)} | {"demo.yaml", "replay_cpu.yaml"} <= names


@pytest.mark.parametrize("i", range(1, 10))
def test_table3_config_matches_the_model_table(i: int) -> None:
    data = yaml.safe_load((REPO / "configs" / "kitti_mots" / f"table3_cfg{i}.yaml").read_text())
    network = data["model"]["init_args"]["network"]
    expected = TABLE3_CONFIGS[f"cfg{i}"].to_dict()
    assert {k: network[k] for k in STRUCTURE} == {k: expected[k] for k in STRUCTURE}
    init = data["model"]["init_args"]
    # Adam at 1e-4 with warm-up and a cosine by step: fit for an ImageNet start with random heads
    # (Track R-CNN's 5e-7 assumed a whole pretrained Mask R-CNN; it stays a documented variant)
    assert (init["optimizer"], init["lr"], init["lr_schedule"]) == ("adam", 1e-4, "cosine")
    assert init["warmup_steps"] > 0 and init["pretrained_backbone"] is None
    assert data["data"]["init_args"]["window"] == 8
    assert network["norm"] == "frozen_bn" and network["box_batch_size_per_image"] == 64
    assert data["data"]["init_args"]["root"] == "/path/to/KITTI_MOTS"


@pytest.mark.parametrize("config", CONFIGS, ids=lambda p: p.relative_to(REPO / "configs").as_posix())
def test_config_runs_one_step_at_tiny_size(config: Path, tiny_root: Path, tmp_path: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cli = SegTrackCLI(args=["fit", "--config", str(config), *tiny_overrides(tiny_root, tmp_path)])
    trainer = cli.trainer
    assert trainer.global_step == 1
    metrics = trainer.callback_metrics
    for name in ("train/loss", "train/loss_mask", "train/weighted/loss_association"):
        assert name in metrics and bool(metrics[name].isfinite())
    # Validation ran the real pipeline (detections -> tracker -> evaluation) on the val windows.
    assert "val/sMOTSA_car" in metrics and "val/sMOTSA_pedestrian" in metrics
    # The network kept the config's structure.
    written = yaml.safe_load(config.read_text())["model"]["init_args"]["network"]
    built = cli.model.model_config.to_dict()
    for key in STRUCTURE:
        if key in written:
            assert built[key] == written[key], key
