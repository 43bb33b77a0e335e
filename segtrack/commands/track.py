"""``segtrack track`` (= ``python infer.py``): run a trained checkpoint on a video, folder or dataset.

Writes into ``--out``: ``<seq>.txt`` (KITTI MOTS), ``<seq>_overlay.mp4`` (unless ``--no-video``),
``instances/<seq>/<frame:06d>.png`` (with ``--png``) and ``summary.json``; the folder appears only
when the whole run succeeds. See :mod:`segtrack.inference.runner` for the details.
``--method classic`` runs :func:`segtrack.classic.track_classic_source` instead (a fixed camera,
no checkpoint; settings in ``--config``) and writes the same outputs.
"""

from __future__ import annotations

import argparse
import dataclasses

from segtrack.cli import CommandError
from segtrack.inference.arguments import add_run_arguments, run_options
from segtrack.utils.argtypes import image_size

# Lazy: segtrack.inference.runner and segtrack.pipeline (torch) are imported inside run(), so that
# `segtrack track --help` stays quick (see segtrack/cli.py).


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--method", choices=("network", "classic"), default="network", metavar="KIND",
                        help="network (default): a trained checkpoint; classic: the training-free fixed-camera tracker "
                        "(background model, blobs, JPDA, mean shift, EKF; no checkpoint, settings in --config)")
    parser.add_argument("--checkpoint", default=None, metavar="CKPT", help="segtrack checkpoint (.ckpt) written by training (--method network)")
    parser.add_argument("--config", default=None, metavar="YAML",
                        help="--method classic: its settings (default: the values of configs/classic/default.yaml)")
    add_run_arguments(parser, network="the checkpoint")
    parser.add_argument("--half", action="store_true", help="float16 autocast (CUDA only)")
    parser.add_argument("--input-size", type=image_size, default=None, metavar="HxW", help="network input size (default: from the checkpoint's config)")


def run(args: argparse.Namespace) -> int:
    if args.method == "classic":
        return _run_classic(args)
    if args.checkpoint is None:
        raise CommandError("--checkpoint is required (or --method classic, which needs none)")
    if args.config is not None:
        raise CommandError("--config is the classic tracker's settings (--method classic); the network's tracker takes --tracker")
    from segtrack.inference.runner import report_run, track_source
    from segtrack.pipeline import DEFAULT_WINDOW
    from segtrack.pipeline.checkpoint import CheckpointFile

    outputs, stream = run_options(args)
    stream = dataclasses.replace(stream, half=args.half, input_size=args.input_size)
    network = CheckpointFile(args.checkpoint)
    if args.keep is not None:
        # Checked here so the message names the arguments (the scheduler only knows "keep").
        window = args.window
        if window is None:
            window = int((network.recorded_streaming() or {}).get("window", DEFAULT_WINDOW))
        if args.keep > window:
            raise CommandError(f"--keep {args.keep} must be at most the window length {window} (--window)")
    try:
        summary = track_source(network, args.source, outputs, stream, args.tracker, seqmap=args.seqmap,
                               max_frames=args.max_frames, progress=not args.quiet)
    except OSError as err:
        if isinstance(err, (FileNotFoundError, FileExistsError)):
            raise
        raise CommandError(str(err)) from err
    return report_run("segtrack track", args.out, args.source, summary, args.strict)


def _run_classic(args: argparse.Namespace) -> int:
    # Lazy, like the network path: declaring the options must stay light.
    from segtrack.classic import track_classic_source
    from segtrack.inference.runner import report_run

    network_only = [flag for flag, given in (
        ("--checkpoint", args.checkpoint is not None), ("--tracker", args.tracker is not None), ("--window", args.window is not None),
        ("--keep", args.keep is not None), ("--device", args.device != "cpu"), ("--half", args.half),
        ("--input-size", args.input_size is not None)) if given]
    if network_only:
        raise CommandError(f"--method classic takes no {', '.join(network_only)} (network options; its settings are in --config)")
    summary = track_classic_source(args.source, args.out, args.config, write_png=args.png, write_video=not args.no_video,
                                   trajectories=args.trajectories, overwrite=args.overwrite, seqmap=args.seqmap,
                                   progress=not args.quiet, max_frames=args.max_frames)
    return report_run("segtrack track", args.out, args.source, summary, args.strict)
