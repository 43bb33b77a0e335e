"""``segtrack track`` (= ``python infer.py``): run a trained checkpoint on a video, folder or dataset.

Writes into ``--out``: ``<seq>.txt`` (KITTI MOTS), ``<seq>_overlay.mp4`` (unless ``--no-video``),
``instances/<seq>/<frame:06d>.png`` (with ``--png``) and ``summary.json``; the folder appears only
when the whole run succeeds. ``--geometry CALIB [--poses POSES] [--geometry-config YAML] [--right-source PATH]`` adds
each track's distance and the driver warnings: ``<seq>_warnings.json``, the sequence's
``geometry`` in ``summary.json`` and distance labels in the overlay video. See :mod:`segtrack.inference.runner` for the details.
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
    parser.add_argument("--geometry", default=None, metavar="CALIB",
                        help="road geometry of the tracks (distance, driver warnings -> <seq>_warnings.json): a camera "
                        "calibration YAML (Camera.fx/fy/cx/cy/width/height) or a folder of <seq>.yaml, one per sequence")
    parser.add_argument("--poses", default=None, metavar="POSES",
                        help="with --geometry: ego poses (one 3x4 camera-to-world line per frame) or a folder of <seq>.txt")
    parser.add_argument("--geometry-config", default=None, metavar="YAML",
                        help="with --geometry: its settings (default: the values of configs/geometry/default.yaml)")
    parser.add_argument("--right-source", default=None, metavar="PATH",
                        help="with --geometry: the right camera for stereo depth (needs Camera.bf in the calibration): a video "
                        "or image folder beside a single --source, or a dataset root with image_03/<seq>")


def run(args: argparse.Namespace) -> int:
    if args.method == "classic":
        return _run_classic(args)
    if args.checkpoint is None:
        raise CommandError("--checkpoint is required (or --method classic, which needs none)")
    if args.config is not None:
        raise CommandError("--config is the classic tracker's settings (--method classic); the network's tracker takes --tracker")
    from segtrack.inference.runner import GeometryOptions, report_run, track_source
    from segtrack.pipeline import DEFAULT_WINDOW
    from segtrack.pipeline.checkpoint import CheckpointFile

    if args.geometry is None:
        given = [flag for flag, value in (("--poses", args.poses), ("--geometry-config", args.geometry_config),
                                          ("--right-source", args.right_source)) if value is not None]
        if given:
            raise CommandError(f"{' and '.join(given)} {'needs' if len(given) == 1 else 'need'} --geometry CALIB")
    geometry = None if args.geometry is None else GeometryOptions(args.geometry, args.poses, args.geometry_config, args.right_source)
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
                               max_frames=args.max_frames, progress=not args.quiet, geometry=geometry)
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
    geometry_flags = [flag for flag, value in (("--geometry", args.geometry), ("--poses", args.poses),
                                               ("--geometry-config", args.geometry_config),
                                               ("--right-source", args.right_source)) if value is not None]
    if geometry_flags:
        raise CommandError(f"--method classic takes no {', '.join(geometry_flags)} (road geometry runs with --method network)")
    summary = track_classic_source(args.source, args.out, args.config, write_png=args.png, write_video=not args.no_video,
                                   trajectories=args.trajectories, overwrite=args.overwrite, seqmap=args.seqmap,
                                   progress=not args.quiet, max_frames=args.max_frames)
    return report_run("segtrack track", args.out, args.source, summary, args.strict)
