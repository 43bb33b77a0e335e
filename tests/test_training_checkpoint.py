"""Checkpoints rebuild the network from the file alone; bad files fail with clear errors."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
import torch

from segtrack.models import ModelConfig
from segtrack.synth import generate_procedural
from segtrack.training.checkpoint import CheckpointError, load_network, read_checkpoint
from segtrack.training.cli import SegTrackCLI

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, SegTrackCLI]:
    work = tmp_path_factory.mktemp("ckpt")
    root = generate_procedural(work / "proc", sequences=2, frames=4, height=64, width=96)
    args = [
        "fit", "--config", str(REPO / "configs" / "demo.yaml"),
        "--data.init_args.root", str(root), "--data.init_args.window", "2", "--data.init_args.num_workers", "0",
        "--data.init_args.generate_procedural", "null",
        "--model.init_args.network.base_width", "8", "--model.init_args.network.temporal_hidden", "8",
        "--model.init_args.network.mask_head_channels", "8",
        "--model.init_args.tracker_config", str(REPO / "configs" / "tracker" / "default.yaml"),
        "--model.init_args.tracker_overrides", "{classes: {car: {score_threshold: 0.6}}}",
        "--trainer.max_epochs", "1", "--trainer.limit_train_batches", "2", "--trainer.limit_val_batches", "1",
        "--trainer.max_time", "null", "--trainer.logger", "false", "--trainer.check_val_every_n_epoch", "1", "--trainer.val_check_interval", "1.0",
        "--checkpoint_root", str(work / "ckpt"), "--run_name", "rt",
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cli = SegTrackCLI(args=args)
    return work / "ckpt" / "rt", cli


def test_run_folder_layout(trained: tuple[Path, SegTrackCLI]) -> None:
    run_dir, _ = trained
    names = {p.name for p in run_dir.iterdir()}
    assert "last.ckpt" in names and "config.yaml" in names
    assert not any(n.startswith("last-v") for n in names), names  # one last.ckpt, no versioned copies
    assert any(n.startswith("best-") and n.endswith(".ckpt") for n in names)  # by val/sMOTSA_mean
    assert "demo.yaml" not in names and "base_width: 8" in (run_dir / "config.yaml").read_text()


def test_load_network_round_trip(trained: tuple[Path, SegTrackCLI]) -> None:
    run_dir, cli = trained
    net, cfg, meta = load_network(run_dir / "last.ckpt")
    assert isinstance(cfg, ModelConfig)
    assert cfg == cli.model.model_config
    assert (cfg.base_width, cfg.temporal, cfg.association_source, cfg.pono_stages) == (8, "bilstm", "mask", [1, 2, 3, 4])
    # last.ckpt is refreshed at the end of fit, after the one epoch completed (epoch counter 1).
    assert meta["global_step"] == 2 and meta["epoch"] == 1
    # The tracker the run validated with travels in the checkpoint, overrides merged per class.
    tracker = meta["tracker_config"]["classes"]
    assert tracker["car"]["score_threshold"] == 0.6 and tracker["car"]["keep_alive"] == 4
    assert meta["hyper_parameters"]["optimizer"] == "adam"
    assert not net.training
    original = cli.model.net.eval()
    images = torch.rand(2, 3, 64, 96, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        _, expected = original(images)
        _, got = net(images)
    assert len(got) == len(expected) == 2
    for a, b in zip(expected, got):
        assert a.keys() == b.keys()
        for key in a:
            torch.testing.assert_close(a[key], b[key])
    for name, value in original.state_dict().items():
        torch.testing.assert_close(net.state_dict()[name], value)


def test_checkpoint_loads_with_weights_only_and_plain_model_config(trained: tuple[Path, SegTrackCLI]) -> None:
    run_dir, _ = trained
    ckpt = torch.load(run_dir / "last.ckpt", map_location="cpu", weights_only=True)
    model_config = ckpt["hyper_parameters"]["model_config"]
    assert type(model_config) is dict
    assert ModelConfig.from_dict(model_config).base_width == 8


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match=r"nothere\.ckpt: checkpoint file not found"):
        load_network(tmp_path / "nothere.ckpt")


def test_garbage_file(tmp_path: Path) -> None:
    bad = tmp_path / "garbage.ckpt"
    bad.write_bytes(b"this is not a checkpoint\n" * 10)
    with pytest.raises(CheckpointError, match=r"garbage\.ckpt: not a segtrack checkpoint \(torch\.load"):
        load_network(bad)


def test_foreign_torch_file(tmp_path: Path) -> None:
    other = tmp_path / "resnet.pth"
    torch.save({"conv1.weight": torch.zeros(1)}, other)
    with pytest.raises(CheckpointError, match=r"resnet\.pth: not a segtrack checkpoint \(no 'state_dict'"):
        read_checkpoint(other)
    lightning_like = tmp_path / "other.ckpt"
    torch.save({"state_dict": {}, "hyper_parameters": {"lr": 1.0}}, lightning_like)
    with pytest.raises(CheckpointError, match=r"other\.ckpt: .*no plain-dict 'model_config'"):
        load_network(lightning_like)


def test_pickled_objects_are_refused(tmp_path: Path) -> None:
    import argparse

    path = tmp_path / "pickled.ckpt"  # an arbitrary class: loading it would run pickled code
    torch.save({"state_dict": {}, "hyper_parameters": {"model_config": {}}, "extra": argparse.Namespace(a=1)}, path)
    with pytest.raises(CheckpointError, match=r"pickled\.ckpt: not a segtrack checkpoint \(torch\.load\(weights_only=True\)"):
        load_network(path)


def test_torchscript_file_is_named_as_such(tmp_path: Path) -> None:
    # Regression: passing an exported model.pt to infer.py gave torch's long weights_only message.
    path = tmp_path / "model.pt"
    torch.jit.save(torch.jit.script(torch.nn.Linear(2, 2)), str(path), _extra_files={"meta.json": "{}"})
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no torch.load "looks like a TorchScript archive" warning either
        with pytest.raises(CheckpointError, match=r"model\.pt: this is a TorchScript file .*run_exported"):
            read_checkpoint(path)
