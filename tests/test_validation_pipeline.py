"""Validation during training is the pipeline users run: its ``val/*`` equal what ``segtrack track``
with the checkpoint plus ``segtrack eval`` report on the same val sequences, and the checkpoint
records the window and streaming settings that ``segtrack track`` then uses by default."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import pytest
import torch

from segtrack.cli import main
from segtrack.models.checkpoint import load_network
from segtrack.inference import OutputOptions, track_source
from segtrack.pipeline import STREAMING_KEY, LoadedNetwork, StreamOptions, flatten_metrics
from segtrack.synth import generate_procedural
from segtrack.training.cli import SegTrackCLI

REPO = Path(__file__).resolve().parents[1]
# Thresholds for a network trained two steps (its scores stay below 0.3), with ByteTrack's second
# association on: the detections scoring between the low and the main thresholds must survive the
# score floor validation applies (the lower of the two), those below it need not.
TRACKER = ("{classes: {car: {score_threshold: 0.12, low_score_threshold: 0.06, min_mask_area: 5}, "
           "pedestrian: {score_threshold: 0.11, low_score_threshold: 0.05, min_mask_area: 5}}}")


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, SegTrackCLI]:
    torch.set_num_threads(1)
    work = tmp_path_factory.mktemp("valpipe")
    # Two val sequences of 7 frames: with window 4 the bilstm keeps 2 per window, so the stream
    # overlaps, carries state and ends with a short window.
    root = generate_procedural(work / "proc", sequences=3, frames=7, height=64, width=96, val_sequences=2, seed=1)
    args = [
        "fit", "--config", str(REPO / "configs" / "demo.yaml"),
        "--data.init_args.root", str(root), "--data.init_args.window", "4", "--data.init_args.num_workers", "0",
        "--data.init_args.generate_procedural", "null",
        "--model.init_args.network.base_width", "8", "--model.init_args.network.temporal_hidden", "8",
        "--model.init_args.network.mask_head_channels", "8", "--model.init_args.network.box_score_thresh", "0.01",
        "--model.init_args.tracker_overrides", TRACKER,
        "--trainer.max_epochs", "1", "--trainer.limit_train_batches", "2", "--trainer.max_steps", "2",
        "--trainer.max_time", "null", "--trainer.logger", "false", "--trainer.check_val_every_n_epoch", "1",
        "--trainer.val_check_interval", "1.0", "--trainer.enable_progress_bar", "false",
        "--checkpoint_root", str(work / "ckpt"), "--run_name", "vp",
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cli = SegTrackCLI(args=args)
        # Validate the weights last.ckpt holds (fit's own validation ran on the same ones).
        cli.trainer.validate(cli.model, datamodule=cli.datamodule, verbose=False)
    return root, work / "ckpt" / "vp" / "last.ckpt", cli


def test_validation_metrics_equal_segtrack_track_plus_eval(trained, tmp_path: Path) -> None:
    root, ckpt, cli = trained
    validated = flatten_metrics(cli.model.last_val_metrics)
    out = tmp_path / "out"
    assert main(["track", "--checkpoint", str(ckpt), "--source", str(root), "--seqmap",
                 str(root / "seqmaps" / "val.seqmap"), "--out", str(out), "--no-video", "--quiet"]) == 0
    report = tmp_path / "eval.json"
    assert main(["eval", "--gt", str(root), "--results", str(out), "--seqmap", str(root / "seqmaps" / "val.seqmap"),
                 "--json", "--output", str(report)]) == 0
    evaluated = flatten_metrics(json.loads(report.read_text()))
    assert sorted(validated) == sorted(evaluated) and "val/sMOTSA_car" in validated
    for name, value in evaluated.items():
        assert validated[name] == pytest.approx(value, abs=1e-6), name
    # Not a vacuous match: the network found and tracked something on the val sequences.
    summary = json.loads((out / "summary.json").read_text())
    assert summary["tracks"]["car"] + summary["tracks"]["pedestrian"] > 0
    assert sum(cli.model.last_val_metrics[c]["TP"] + cli.model.last_val_metrics[c]["FP"] for c in ("car", "pedestrian")) > 0
    # What Lightning logged (float32) is the same report.
    logged = cli.trainer.callback_metrics
    for name, value in evaluated.items():
        assert float(logged[name]) == pytest.approx(value, rel=1e-6, abs=1e-4), name


def test_checkpoint_records_the_training_window_and_track_uses_it(trained, tmp_path: Path) -> None:
    root, ckpt, _ = trained
    _, cfg, meta = load_network(ckpt)
    # The demo config streams without overlap (stream_overlap 0): keep = window.
    assert meta["hyper_parameters"][STREAMING_KEY] == {"window": 4, "keep": 4, "offset": 0, "mask_threshold": 0.5,
                                                      "keep_rule": "temporal"}
    network = LoadedNetwork(*load_network(ckpt))
    summary = track_source(network, root / "image_02" / "0002", OutputOptions(tmp_path / "default", video=False), progress=False)
    assert (summary["window"], summary["keep"], summary["offset"]) == (4, 4, 0)
    assert json.loads((tmp_path / "default" / "summary.json").read_text())["window"] == 4
    # An explicit window still wins, with keep recomputed for it by the same rule (no overlap).
    summary = track_source(network, root / "image_02" / "0002", OutputOptions(tmp_path / "w6", video=False), StreamOptions(window=6),
                           progress=False)
    assert (summary["window"], summary["keep"]) == (6, 6)
