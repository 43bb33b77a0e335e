"""``segtrack demo``: the whole pipeline on the built-in procedural dataset, on a CPU, in minutes.

1. generates the procedural dataset (KITTI MOTS layout) into ``OUT/data``;
2. trains ``configs/demo.yaml`` (the paper's model, shrunk) with checkpoints in
   ``OUT/checkpoints/demo/`` and TensorBoard logs in ``OUT/tensorboard/``;
3. tunes the tracker's per-class score thresholds and embedding distances, and which of two
   overlapping masks keeps the pixels (``overlap_priority``), on the *train*
   sequences (``segtrack tune``; written to ``OUT/tracker.yaml``, the trials to
   ``OUT/tune.json``), never on val;
4. tracks the val sequences with the trained checkpoint and that tracker (``OUT/tracks/<seq>.txt``,
   ``OUT/tracks/<seq>_overlay.mp4``), copies the first overlay video to ``OUT/overlay.mp4`` and
   one of its frames to ``OUT/overlay_frame.png``;
5. evaluates against the ground truth, writes ``OUT/metrics.json`` (the ``segtrack eval --json``
   layout, plus a ``"demo"`` entry with timings) and prints the metrics table.

``OUT`` is built in a temporary sibling and appears only when every step succeeded. ``--fast``
runs a tiny version (a few frames, a few steps) that checks the pipeline in about a minute.
``--threads`` sets torch's intra-op threads (default ``auto``: see :func:`auto_threads`).

Training runs the config's fixed number of optimiser steps (``--steps`` overrides it) with the
schedule by step, from seed 0, so two runs with the same thread count give the same network and
the same metrics; the thread count changes the order of floating-point sums (two threads do not
reproduce one thread's numbers bit for bit), so it is recorded in ``metrics.json``
(``demo.threads``): pin it with ``--threads N`` to compare runs.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
import warnings
from pathlib import Path
from typing import Any

from segtrack.cli import CommandError
from segtrack.data import read_seqmap, write_seqmap
from segtrack.utils.argtypes import positive_int
from segtrack.utils.atomic import atomic_directory, atomic_write_text

# Lazy: training, tuning, tracking and the metrics (torch, Lightning, scipy, OpenCV) are imported
# inside the functions that run them, so that `segtrack demo --help` stays quick (see segtrack/cli.py).

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_CONFIG = REPO_ROOT / "configs" / "demo.yaml"

# --fast: every size cut to the bone; the numbers it prints mean nothing, the pipeline is checked.
FAST_OVERRIDES: list[str] = [
    "--data.init_args.generate_procedural.sequences", "2",
    "--data.init_args.generate_procedural.val_sequences", "1",
    "--data.init_args.generate_procedural.frames", "6",
    "--data.init_args.generate_procedural.height", "64",
    "--data.init_args.generate_procedural.width", "96",
    "--data.init_args.window", "3",
    "--data.init_args.num_workers", "0",
    "--trainer.max_epochs", "1",
    "--trainer.limit_train_batches", "2",
    "--trainer.check_val_every_n_epoch", "1",
    "--trainer.val_check_interval", "1.0",
    "--last_every_n_steps", "0",
    "--model.init_args.network.base_width", "8",
    "--model.init_args.network.temporal_hidden", "8",
    "--model.init_args.network.mask_head_channels", "8",
    "--model.init_args.network.rpn_pre_nms_top_n_test", "50",
    "--model.init_args.network.rpn_post_nms_top_n_test", "20",
    "--model.init_args.network.detections_per_img", "10",
]


# Fewer candidates than `segtrack tune`'s defaults, on the first 32 train sequences (640 frames
# at 128x256, about 40 s on 2 cores): the tracker has a handful of knobs, more sequences only
# cost time (48 took 55-85 s).
DEMO_THRESHOLDS = (0.5, 0.7, 0.8, 0.85, 0.9, 0.94, 0.97)
DEMO_DISTANCES = (0.5, 1.0, 2.0)
DEMO_OVERLAP_PRIORITIES = ("score", "nearest")
DEMO_TUNE_SEQUENCES = 32


def _tune_subset(train_seqmap: Path, out: Path, count: int) -> Path:
    """The first ``count`` entries of ``train_seqmap``, written to ``out`` (all of them if fewer)."""
    entries = read_seqmap(train_seqmap)
    write_seqmap(out, entries[:count])
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="runs/demo", metavar="DIR",
                        help="output folder (default runs/demo; refused if it exists, unless --overwrite)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out folder")
    parser.add_argument("--fast", action="store_true", help="tiny run that checks the whole pipeline in about a minute")
    parser.add_argument("--config", default=str(DEFAULT_CONFIG), metavar="YAML",
                        help=f"training config (default {DEFAULT_CONFIG.relative_to(REPO_ROOT)})")
    parser.add_argument("--steps", type=positive_int, default=None, metavar="N",
                        help="optimiser steps to train (default: the config's trainer.max_steps); the "
                             "learning-rate schedule anneals over them")
    parser.add_argument("--threads", default="auto", metavar="N",
                        help="torch intra-op threads for training and tracking (default auto: every core, "
                             "up to 4, when the machine is idle, else 1 plus a data-loading worker)")


def auto_threads(cores: int | None = None, busy_cores: float | None = None) -> int:
    """Intra-op threads for ``--threads auto``: every core (up to 4) on an idle machine, else 1.

    On 2 idle cores two threads train the demo 1.25x faster than one thread plus a data-loading
    worker (200 steps: 42.9 s against 53.7 s). But OpenMP threads that share a core with other
    load stall each other at every barrier (0.5 against 3.7 steps/s with one thread, measured
    on this 2-core machine under load), so a machine whose other processes keep a quarter of a
    core or more busy (:func:`busy_cores_now`) gets 1.
    """
    if cores is None:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if busy_cores is None:
        busy_cores = busy_cores_now()
    if cores < 2 or busy_cores >= 0.25:
        return 1
    return min(cores, 4)


def busy_cores_now(seconds: float = 0.5) -> float:
    """How many cores other processes keep busy right now (from ``/proc/stat`` over ``seconds``).

    The load average would still count a ``pip install`` that just finished; this looks at the
    present. Without ``/proc/stat`` (not Linux) the 1-minute load average is used.
    """

    def sample() -> tuple[int, int] | None:
        try:
            with open("/proc/stat", encoding="ascii") as f:
                fields = [int(v) for v in f.readline().split()[1:]]
        except (OSError, ValueError):
            return None
        idle = fields[3] + (fields[4] if len(fields) > 4 else 0)  # idle + iowait
        return sum(fields), idle

    first = sample()
    if first is None:
        return float(os.getloadavg()[0]) if hasattr(os, "getloadavg") else 0.0
    time.sleep(seconds)
    second = sample()
    if second is None or second[0] <= first[0]:
        return 0.0
    total, idle = second[0] - first[0], second[1] - first[1]
    cores = os.cpu_count() or 1
    return max(0.0, (total - idle) / total) * cores


def _train(config: Path, tmp: Path, extra: list[str]) -> Any:
    from segtrack.training.cli import SegTrackCLI

    # LightningCLI warns when args= is given while sys.argv holds the demo's own arguments.
    warnings.filterwarnings("ignore", message="LightningCLI's args parameter")

    args = [
        "fit", "--config", str(config),
        "--run_name", "demo",
        "--checkpoint_root", str(tmp / "checkpoints"),
        "--log_root", str(tmp / "tensorboard"),
        "--data.init_args.root", str(tmp / "data"),
        *extra,
    ]
    return SegTrackCLI(args=args)


def _first_frame_png(video: Path, target: Path, index: int) -> None:
    import cv2

    cap = cv2.VideoCapture(str(video))
    try:
        frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) or 1
        cap.set(cv2.CAP_PROP_POS_FRAMES, min(index, frames - 1))
        ok, image = cap.read()
    finally:
        cap.release()
    if not ok:
        raise CommandError(f"{video}: cannot read a frame of the overlay video")
    if not cv2.imwrite(str(target), image):
        raise CommandError(f"{target}: cannot write the PNG")


def run(args: argparse.Namespace) -> int:
    import torch

    from segtrack.inference.runner import OutputOptions, track_source
    from segtrack.inference.tune import tune_checkpoint
    from segtrack.metrics import evaluate_dirs, format_table, to_json
    from segtrack.pipeline import StreamOptions
    from segtrack.pipeline.checkpoint import CheckpointFile

    config = Path(args.config)
    if not config.is_file():
        raise CommandError(f"--config {config}: not found (the demo config lives in the repository's configs/)")
    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise FileExistsError(f"output {out} exists; pass --overwrite to replace it")
    extra = list(FAST_OVERRIDES) if args.fast else []
    if args.steps is not None:
        extra += ["--trainer.max_steps", str(args.steps)]

    if args.threads == "auto":
        threads = auto_threads()
    else:
        try:
            threads = int(args.threads)
        except ValueError:
            threads = 0
        if threads < 1:
            raise CommandError(f"--threads: expected auto or an integer >= 1, got {args.threads}")
    torch.set_num_threads(threads)
    if threads > 1 and not args.fast:
        # The threads take every core: load the (small) windows in the training process instead
        # of a worker that would compete with them.
        extra += ["--data.init_args.num_workers", "0"]
    started = time.perf_counter()
    timings: dict[str, float] = {}
    with atomic_directory(out, overwrite=args.overwrite, inputs=[config]) as tmp:
        print(f"segtrack demo: training {config} with {threads} thread(s) (outputs in {out})", file=sys.stderr)
        cli = _train(config, tmp, extra)
        timings["train_s"] = time.perf_counter() - started
        trainer, datamodule = cli.trainer, cli.datamodule
        saved = Path(trainer.checkpoint_callback.dirpath) / "config.yaml"
        if saved.is_file():
            # The run's config must name where the folder ends up, so that it can be resumed
            # (python train.py fit --config OUT/checkpoints/demo/config.yaml --ckpt_path last);
            # absolute, since relative paths in a config file are read against the file's folder.
            atomic_write_text(saved, saved.read_text().replace(str(tmp), str(out.resolve())))
        last = Path(trainer.checkpoint_callback.dirpath) / "last.ckpt"
        if not last.is_file():
            raise CommandError(f"training wrote no checkpoint ({last}); see the messages above")
        data_root = Path(datamodule.root)
        seqmap = Path(datamodule._seqmap(datamodule.val_seqmap))

        t0 = time.perf_counter()
        train_seqmap = Path(datamodule._seqmap(datamodule.train_seqmap))
        tune_seqmap = _tune_subset(train_seqmap, tmp / "tune.seqmap", DEMO_TUNE_SEQUENCES)
        print(f"segtrack demo: tuning the tracker on {len(read_seqmap(tune_seqmap))} train sequences "
              f"({train_seqmap.name})", file=sys.stderr)
        stream = StreamOptions(window=datamodule.val_window)
        tuned = tune_checkpoint(str(last), data_root, tune_seqmap, stream=stream,
                                thresholds=DEMO_THRESHOLDS, distances=DEMO_DISTANCES,
                                overlap_priorities=DEMO_OVERLAP_PRIORITIES)
        atomic_write_text(tmp / "tracker.yaml", f"# segtrack demo: tuned on {train_seqmap} "
                          f"(the sequences in tune.seqmap)\n" + tuned.config.to_yaml())
        atomic_write_text(tmp / "tune.json", json.dumps(tuned.to_dict(), indent=2) + "\n")
        timings["tune_s"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        summary = track_source(CheckpointFile(last), data_root, OutputOptions(tmp / "tracks"), stream,
                               tuned.config, seqmap=seqmap, progress=False)
        timings["track_s"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        report = evaluate_dirs(data_root, tmp / "tracks", seqmap)
        timings["eval_s"] = time.perf_counter() - t0

        videos = sorted((tmp / "tracks").glob("*_overlay.mp4"))
        if not videos:
            raise CommandError(f"tracking wrote no overlay video in {tmp / 'tracks'}")
        shutil.copyfile(videos[0], tmp / "overlay.mp4")
        _first_frame_png(videos[0], tmp / "overlay_frame.png", index=summary["sequences"][videos[0].name[:-len("_overlay.mp4")]]["frames"] // 2)
        timings["total_s"] = time.perf_counter() - started
        report_with_demo = dict(report)
        report_with_demo["demo"] = {
            "config": str(config),
            "fast": bool(args.fast),
            "checkpoint": str(out / "checkpoints" / "demo" / "last.ckpt"),
            "global_step": int(trainer.global_step),
            "epochs": int(trainer.current_epoch),
            "seconds": {k: round(v, 1) for k, v in timings.items()},
            "tracking_fps": round(float(summary["fps"]), 2),
            "threads": threads,
            "tracker": {**{name: {k: cc[k] for k in ("score_threshold", "max_embedding_distance")}
                           for name, cc in tuned.config.to_dict()["classes"].items()},
                        "overlap_priority": tuned.config.overlap_priority},
        }
        atomic_write_text(tmp / "metrics.json", to_json(report_with_demo))
    print(format_table(report, per_sequence=False))
    print(f"segtrack demo: {trainer.global_step} steps, {timings['total_s'] / 60:.1f} min in all "
          f"(train {timings['train_s'] / 60:.1f}); metrics in {out / 'metrics.json'}, video {out / 'overlay.mp4'}")
    return 0
