"""The command-line options of a tracking run, shared by ``segtrack track`` and the exported runner.

Both commands read the same source, write the same outputs and stream the same way; only the
network differs (a checkpoint or an exported file), so the options they share are declared once
here, and :func:`run_options` turns them into the option objects :func:`~segtrack.inference.track_source`
takes. Each command adds its own network options (``--checkpoint``, ``--model``, ...). Nothing
here imports torch until :func:`run_options` runs, so ``--help`` stays quick.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from segtrack.utils.argtypes import checked_device, positive_int

if TYPE_CHECKING:  # imported by run_options only: declaring the options must not import torch
    from segtrack.inference.runner import OutputOptions
    from segtrack.pipeline import StreamOptions


def add_run_arguments(parser: argparse.ArgumentParser, *, network: str) -> None:
    """Add the source, output, streaming and reporting options; ``network`` names where the
    defaults come from in the help (``the checkpoint``, ``the exported file``)."""
    parser.add_argument(
        "--source",
        required=True,
        metavar="PATH",
        help="video file, folder of images, KITTI sequence folder (image_02/<seq>) or dataset root (with image_02/)",
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder (refused if it exists, unless --overwrite)")
    parser.add_argument("--tracker", metavar="YAML", default=None,
                        help=f"tracker config (default: the one stored in {network}, else configs/tracker/default.yaml's values)")
    parser.add_argument("--seqmap", metavar="FILE", default=None, help="with a dataset root: the sequences and frame ranges to run")
    parser.add_argument("--window", type=positive_int, default=None, metavar="T",
                        help=f"frames per network window (default: the window {network} records, else 8)")
    parser.add_argument("--keep", type=positive_int, default=None, metavar="K",
                        help="frames emitted per window, 1..T (default: by temporal module; bilstm T/2, conv3d T-2*layers, else T)")
    parser.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    parser.add_argument("--png", action="store_true", help="also write 16-bit PNG instance maps")
    parser.add_argument("--no-video", action="store_true", help="do not write the overlay video")
    parser.add_argument("--trajectories", action="store_true", help="draw each track's recent path in the overlay video")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out folder")
    parser.add_argument("--max-frames", type=positive_int, default=None, metavar="N", help="read at most N frames of each sequence")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, also --no-progress (warnings are still printed)")
    # The same switch under its other name, left out of the help so that the help's columns stay.
    parser.add_argument("--no-progress", dest="quiet", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument(
        "--strict",
        action="store_true",
        help="exit with status 1 when a sequence lost frames (a video that ends before the length its container "
        "announces, or corrupt frames skipped). The outputs are still written: the frames that were read are "
        "tracked correctly at their true indices, the lost ones cannot be re-read from the same file, and "
        "summary.json says which were lost (frames_lost, ended_early, skipped_frames)",
    )


def run_options(args: argparse.Namespace) -> tuple[OutputOptions, StreamOptions]:
    """What :func:`add_run_arguments`' options ask for: ``(outputs, streaming)``."""
    # Lazy: the option classes import torch; `--help` only needs add_run_arguments.
    from segtrack.inference.runner import OutputOptions
    from segtrack.pipeline import StreamOptions

    outputs = OutputOptions(args.out, png=args.png, video=not args.no_video, trajectories=args.trajectories,
                            overwrite=args.overwrite)
    return outputs, StreamOptions(window=args.window, keep=args.keep, device=checked_device(args.device))
