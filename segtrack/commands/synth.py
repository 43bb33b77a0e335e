"""``segtrack synth procedural|replay``: render a built-in dataset in the KITTI MOTS layout."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

# Lazy: segtrack.synth (OpenCV) is imported inside run(), so that `segtrack synth --help` stays
# quick (see segtrack/cli.py).


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="dataset", metavar="DATASET")
    sub.required = True
    proc = sub.add_parser("procedural", help="moving textured car/pedestrian shapes (the demo's dataset)")
    proc.add_argument("--out", required=True, type=Path, help="output dataset root")
    proc.add_argument("--sequences", type=int, default=4, help="number of sequences")
    proc.add_argument("--val-sequences", type=int, default=None, metavar="N",
                      help="the last N sequences are the val split (default max(1, sequences // 4))")
    proc.add_argument("--frames", type=int, default=40, help="frames per sequence")
    proc.add_argument("--height", type=int, default=128, help="frame height in pixels")
    proc.add_argument("--width", type=int, default=256, help="frame width in pixels")
    proc.add_argument("--seed", type=int, default=0, help="random seed (same seed, same bytes)")
    _common(proc)
    rep = sub.add_parser("replay", help="frames rendered for real KITTI MOTS annotations")
    rep.add_argument("--annotations", required=True, type=Path, help="KITTI MOTS root or its instances_txt folder")
    rep.add_argument("--seqmap", required=True, type=Path, help="seqmap of the sequences (and frame ranges) to render")
    rep.add_argument("--out", required=True, type=Path, help="output dataset root")
    rep.add_argument("--scale", type=float, default=0.5, help="output size / source size (default 0.5)")
    rep.add_argument("--seed", type=int, default=0, help="random seed (same seed, same bytes)")
    _common(rep)


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preview", type=Path, default=None, help="also write a contact sheet PNG of the first sequence")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output folder")


def run(args: argparse.Namespace) -> int:
    # Imported here so that `segtrack --help` stays light.
    from segtrack.synth import generate_procedural, render_replay, write_preview

    start = time.perf_counter()
    if args.dataset == "procedural":
        root = generate_procedural(
            args.out, args.sequences, args.frames, args.height, args.width, seed=args.seed, overwrite=args.overwrite,
            val_sequences=args.val_sequences,
        )
    else:
        root = render_replay(args.annotations, args.seqmap, args.out, scale=args.scale, seed=args.seed, overwrite=args.overwrite)
    seconds = time.perf_counter() - start
    meta = json.loads((root / "synth.json").read_text(encoding="utf-8"))
    frames = sum(s["frames"] for s in meta["stats"].values())
    print(f"wrote {root}: {len(meta['stats'])} sequences, {frames} frames in {seconds:.1f} s ({frames / max(seconds, 1e-9):.1f} frames/s)")
    if args.preview is not None:
        print(f"preview: {write_preview(root, args.preview)}")
    return 0
