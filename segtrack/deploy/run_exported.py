"""Standalone runner: track a video with an exported ``model.pt`` and the NumPy tracker.

    python -m segtrack.deploy.run_exported --model model.pt --source VIDEO --out DIR
        [--tracker YAML] [--window T] [--keep K] [--device cpu|cuda] [--png] [--no-video]
        [--trajectories] [--seqmap FILE] [--max-frames N] [--overwrite] [--quiet] [--strict]

Imports torch (+ torchvision's operators, which the scripted graph calls), NumPy, SciPy, OpenCV,
segtrack's tracker (:mod:`segtrack.tracking`) and its streaming/writing code
(:mod:`segtrack.inference`, :mod:`segtrack.pipeline`) - never ``segtrack.models`` or
``segtrack.training``: the network is the TorchScript file. Its options are ``segtrack track``'s
(:mod:`segtrack.inference.arguments`), with ``--model`` in place of ``--checkpoint``.

Same tracks as ``infer.py`` on the same input: it runs the very same streaming loop
(:func:`segtrack.inference.track_source`), with the exported module in place of the network and
these values from the file's ``meta.json``: window length (``window``) and the keep/offset schedule
the model's temporal module needs (from ``model_config``), the input size (the export's fixed
``input_size``, else ``model_config``'s resize rule), and the tracker config (``tracker``, i.e.
the checkpoint's). ``infer.py --checkpoint CKPT --window T [--input-size HxW]`` with the export's
``T`` (default 8) and size gives the same ``<seq>.txt``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from types import SimpleNamespace
from typing import Any, Sequence

import torch

from segtrack.deploy.load import load_exported
from segtrack.inference.arguments import add_run_arguments, run_options
from segtrack.inference.runner import OutputOptions, report_run, track_source
from segtrack.pipeline import LoadedNetwork, StreamOptions, TrackerConfigLike, check_device
from segtrack.utils.signals import SIGTERM_EXIT_STATUS, Terminated, terminate_as_interrupt


def run_exported(
    model: str,
    source: str,
    outputs: OutputOptions,
    stream: StreamOptions = StreamOptions(),
    tracker_config: TrackerConfigLike = None,
    **options: Any,
) -> dict[str, Any]:
    """Track every sequence of ``source`` with the exported file ``model``; outputs as ``infer.py``'s.

    ``options`` are those of :func:`run_module`. Returns the summary written to ``out/summary.json``.
    """
    check_device(stream.device)
    module, meta = load_exported(model, device="cpu")
    return run_module(module, meta, source, outputs, stream, tracker_config, where=str(model), **options)


def run_module(
    module: torch.nn.Module,
    meta: dict[str, Any],
    source: str,
    outputs: OutputOptions,
    stream: StreamOptions = StreamOptions(),
    tracker_config: TrackerConfigLike = None,
    *,
    seqmap: str | None = None,
    max_frames: int | None = None,
    progress: bool = True,
    where: str = "the exported model",
) -> dict[str, Any]:
    """Track ``source`` with a loaded export (``module, meta`` from :func:`load_exported`).

    ``tracker_config`` (``TrackerConfig``, dict or YAML path) replaces the file's tracker;
    ``stream.window`` (at most the export's ``max_window``) and ``stream.keep`` replace its
    schedule, ``stream.device`` is where it runs. The input size, the mask threshold and the
    precision are the file's.
    """
    if stream.half or stream.input_size is not None or stream.mask_threshold is not None:
        raise ValueError(f"{where}: the input size, mask threshold and precision are fixed by the export")
    if meta["dtype"] == "float16" and not stream.device.startswith("cuda"):
        raise ValueError(f"{where}: a float16 (--half) export runs on CUDA only; pass --device cuda")
    T = meta["window"] if stream.window is None else stream.window
    if T > meta["max_window"]:
        raise ValueError(f"--window {T}: {where} accepts windows of at most {meta['max_window']} frames")
    # The fields of ModelConfig the streaming loop reads (resize rule, schedule, embedding size).
    network = LoadedNetwork(module, SimpleNamespace(**meta["model_config"]))  # type: ignore[arg-type]
    size = meta["input_size"]
    # keep=None: track_source picks keep and the band offset from the temporal module, as infer.py.
    stream = dataclasses.replace(stream, window=T, input_size=tuple(size) if size is not None else None,
                                 mask_threshold=float(meta.get("mask_threshold", 0.5)))
    tracker = meta["tracker"] if tracker_config is None else tracker_config
    return track_source(network, source, outputs, stream, tracker, seqmap=seqmap, max_frames=max_frames,
                        progress=progress)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m segtrack.deploy.run_exported",
        description="Track a video, image folder or dataset with an exported segtrack model (model.pt).",
    )
    parser.add_argument("--model", required=True, metavar="MODEL_PT", help="file written by `segtrack export`")
    add_run_arguments(parser, network="the exported file")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    terminate_as_interrupt()
    try:
        outputs, stream = run_options(args)
        summary = run_exported(args.model, args.source, outputs, stream, args.tracker, seqmap=args.seqmap,
                               max_frames=args.max_frames, progress=not args.quiet)
    except (ValueError, OSError) as err:
        print(f"run_exported: error: {err}", file=sys.stderr)
        return 2
    except Terminated:
        print("run_exported: terminated (SIGTERM); nothing half-written was left", file=sys.stderr)
        return SIGTERM_EXIT_STATUS
    return report_run("run_exported", args.out, args.source, summary, args.strict)


if __name__ == "__main__":
    sys.exit(main())
