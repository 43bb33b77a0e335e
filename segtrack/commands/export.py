"""``segtrack export``: write a trained checkpoint as one TorchScript file for deployment.

    segtrack export --checkpoint CKPT --out model.pt [--height H --width W] [--half] [--window T]
                    [--device cpu|cuda] [--tracker YAML] [--with-tracker] [--no-verify] [--overwrite]
    segtrack export --checkpoint CKPT --out model.pt2 --format exported-program --height H --width W
                    [--window T] [--keep K] [--tracker YAML] [--no-verify] [--overwrite]

``--height``/``--width`` below the network's smallest usable side (the larger of the coarsest
stride its RoI heads read and the side of its smallest anchor box; 32 for the demo's network) are
refused: such a file could never detect anything.

The file takes windows ``[T, 3, H, W]`` of uint8/float RGB frames plus the temporal state and
returns per-frame detections and the new state (see :mod:`segtrack.deploy.deployed_module`);
``meta.json`` inside records classes, normalisation, window, input size, tracker defaults and the
configs. ``python -m segtrack.deploy.run_exported --model model.pt ...`` tracks a video with it.

``--with-tracker`` writes network + tracker as one file instead (the tracker built from
``--tracker``, else the checkpoint's config): it takes source-resolution frames and returns tracks
(see :mod:`segtrack.deploy.tracked_module`); ``python -m segtrack.deploy.run_tracked`` and the
C++ program in ``deploy/cpp`` run it.

``--format exported-program`` writes a ``.pt2`` instead: the network's dense part (backbone,
temporal module, RPN head) as a ``torch.export`` ExportedProgram at exactly ``--window`` frames
of ``--height`` x ``--width``, the value-dependent tail (proposal filtering, NMS, RoI heads, mask
pasting) as TorchScript inside the same file (see :mod:`segtrack.deploy.exported_program`).
"""

from __future__ import annotations

import argparse
import sys

from segtrack.cli import CommandError
from segtrack.utils.argtypes import checked_device, positive_int

# Lazy: segtrack.deploy.export (torch) is imported inside run(), so that `segtrack export --help`
# stays quick (see segtrack/cli.py).


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", required=True, metavar="CKPT", help="segtrack checkpoint (.ckpt) written by training")
    parser.add_argument("--out", required=True, metavar="MODEL_PT", help="TorchScript file to write (e.g. model.pt)")
    parser.add_argument("--height", type=positive_int, default=None, metavar="H", help="fix the input height (with --width)")
    parser.add_argument("--width", type=positive_int, default=None, metavar="W", help="fix the input width (with --height)")
    parser.add_argument("--half", action="store_true", help="float16 weights (runs on CUDA; on CPU the file builds and loads)")
    parser.add_argument("--window", type=positive_int, default=8, metavar="T", help="window length = longest window accepted (default 8)")
    parser.add_argument("--format", choices=["torchscript", "exported-program"], default="torchscript",
                        help="torchscript: model.pt (any size, windows up to --window; libtorch loads it); "
                             "exported-program: model.pt2, torch.export of the dense part at exactly --window "
                             "frames of --height x --width, TorchScript tail inside (docs/deploy.md)")
    parser.add_argument("--keep", type=positive_int, default=None, metavar="K",
                        help="exported-program: frames after which the returned state is taken "
                             "(default: the model config's streaming rule)")
    parser.add_argument("--device", default="cpu", help="device to script and verify on: cpu, cuda or cuda:N (default cpu)")
    parser.add_argument("--tracker", metavar="YAML", default=None,
                        help="tracker config to store, or with --with-tracker to build in (default: the checkpoint's)")
    parser.add_argument("--with-tracker", action="store_true",
                        help="one file with network + tracker: source-resolution frames in, tracks out")
    parser.add_argument("--no-verify", action="store_true", help="skip running the exported file against the eager network")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out file")


def run(args: argparse.Namespace) -> int:
    from segtrack.deploy.export import ExportError, ExportOptions, export_checkpoint

    if (args.height is None) != (args.width is None):
        raise CommandError("--height and --width must be given together (or neither, for any input size)")
    if args.format == "exported-program":
        return run_exported_program(args)
    if args.keep is not None:
        raise CommandError("--keep is for --format exported-program; the TorchScript file takes keep per call")
    device = checked_device(args.device)
    try:
        options = ExportOptions(window=args.window, height=args.height, width=args.width, half=args.half,
                                device=device, verify=not args.no_verify, overwrite=args.overwrite,
                                with_tracker=args.with_tracker)
        report = export_checkpoint(args.checkpoint, args.out, options, args.tracker)
    except ExportError as err:
        raise CommandError(f"export check failed, nothing written: {err}") from err
    meta = report["metadata"]
    size = "any size" if meta["input_size"] is None else "{}x{}".format(*meta["input_size"])
    check = report["verify"]
    if check is None:
        note = "not verified"
    elif check["ran"]:
        found = f"{check['tracked_objects']} tracked objects" if "tracked_objects" in check else f"{check['detections']} detections"
        note = f"verified: {found}, max |scripted - eager| = {check['max_abs_diff']:.2g}"
    else:
        note = check["reason"]
    print(
        f"wrote {report['path']} ({report['bytes'] / 1e6:.1f} MB, {meta['contents']}): window {meta['window']} "
        f"(keep {meta['keep']}), "
        f"input {size}, {meta['dtype']}; {note}",
        file=sys.stdout,
    )
    return 0


def run_exported_program(args: argparse.Namespace) -> int:
    """``--format exported-program``: the ``.pt2`` export (options checked here, rc 2 on misuse)."""
    from segtrack.deploy.exported_program import ExportedProgramError, ProgramOptions, export_exported_program

    if args.height is None or args.width is None:
        raise CommandError("--format exported-program needs --height and --width (the program's shapes are fixed)")
    if args.with_tracker:
        raise CommandError("--with-tracker writes a TorchScript file; it cannot be combined with --format exported-program")
    if args.half or checked_device(args.device) != "cpu":
        raise CommandError("--format exported-program writes float32 for the CPU; --half and --device are for the TorchScript file")
    options = ProgramOptions(window=args.window, height=args.height, width=args.width, keep=args.keep,
                             verify=not args.no_verify, overwrite=args.overwrite)
    try:
        report = export_exported_program(args.checkpoint, args.out, options, args.tracker)
    except ExportedProgramError as err:
        raise CommandError(f"export check failed, nothing written: {err}") from err
    meta, check = report["metadata"], report["verify"]
    note = "not verified" if check is None else (
        f"verified: {check['detections']} detections, max |exported - eager| = {check['max_abs_diff']:.2g}")
    print(f"wrote {report['path']} ({report['bytes'] / 1e6:.1f} MB): exported program, window {meta['window']} "
          f"(keep {meta['keep']}), input {meta['input_size'][0]}x{meta['input_size'][1]}, float32; {note}")
    return 0
