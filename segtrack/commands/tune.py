"""``segtrack tune``: pick the tracker's per-class score thresholds (and optionally the low-score
thresholds of ByteTrack's second association) and embedding distances for a
trained checkpoint on labelled sequences, and write them as a tracker YAML for ``segtrack track``.

    segtrack tune --checkpoint ckpt --root DATA --seqmap DATA/seqmaps/train.seqmap --out tracker.yaml
    segtrack track --checkpoint ckpt --tracker tracker.yaml --source DATA --seqmap DATA/seqmaps/val.seqmap --out runs/val

Tune on training sequences, report on held-out ones (see :mod:`segtrack.inference.tune`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from segtrack.cli import CommandError
from segtrack.utils.argtypes import checked_device, image_size, number_list, positive_int
from segtrack.utils.atomic import atomic_write_text, check_outside_inputs

# Lazy: segtrack.inference.tune, segtrack.pipeline (torch) and segtrack.tracking (scipy) are
# imported inside the functions, so that other commands never load them (see segtrack/cli.py);
# `segtrack tune --help` reads its candidate defaults from segtrack.inference.tune.


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from segtrack.inference.tune import DEFAULT_DISTANCES, DEFAULT_THRESHOLDS

    parser.add_argument("--checkpoint", required=True, metavar="CKPT", help="segtrack checkpoint (.ckpt) written by training")
    parser.add_argument("--root", required=True, metavar="DIR", help="labelled dataset root (image_02/, instances_txt/ or instances/)")
    parser.add_argument("--seqmap", metavar="FILE", default=None, help="sequences and frame ranges to tune on (default: every sequence)")
    parser.add_argument("--out", required=True, metavar="YAML", help="tracker config to write (refused if it exists, unless --overwrite)")
    parser.add_argument("--tracker", metavar="YAML", default=None,
                        help="base tracker config (default: the one stored in the checkpoint)")
    parser.add_argument("--thresholds", type=number_list, default=list(DEFAULT_THRESHOLDS), metavar="LIST",
                        help=f"candidate score thresholds (default {','.join(map(str, DEFAULT_THRESHOLDS))}; '' keeps the base)")
    parser.add_argument("--low-thresholds", type=number_list, default=[], metavar="LIST",
                        help="candidate low_score_threshold values (ByteTrack's second association; values at or "
                             "above a class's chosen score threshold are skipped; default: keep the base's)")
    parser.add_argument("--distances", type=number_list, default=list(DEFAULT_DISTANCES), metavar="LIST",
                        help=f"candidate max embedding distances (default {','.join(map(str, DEFAULT_DISTANCES))}; '' keeps the base)")
    parser.add_argument("--overlap-priorities", type=lambda text: [v for v in text.split(",") if v], default=[],
                        metavar="LIST", help="candidate overlap_priority values, e.g. score,nearest (default: keep the base's)")
    parser.add_argument("--window", type=positive_int, default=None, metavar="T",
                        help="frames per network window (default: the window the checkpoint was trained with, else 8)")
    parser.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    parser.add_argument("--input-size", type=image_size, default=None, metavar="HxW", help="network input size (default: from the checkpoint's config)")
    parser.add_argument("--max-frames", type=positive_int, default=None, metavar="N", help="use at most N frames of each sequence")
    parser.add_argument("--iou-rule", choices=("trackeval", "mots_tools"), default="trackeval",
                        help="evaluation matching rule (default trackeval: IoU >= 0.5)")
    parser.add_argument("--json", metavar="FILE", default=None, help="also write every trial as JSON")
    parser.add_argument("--overwrite", action="store_true", help="replace existing --out / --json files")


def format_trials(result) -> str:
    lines = [f"{'class':<11} {'option':<23} {'value':>6} {'sMOTSA':>7} {'MOTSA':>7} {'MOTSP':>7} {'TP':>5} {'FP':>5} {'FN':>5} {'IDS':>4}"]
    for t in result.trials:
        value = t["value"] if isinstance(t["value"], str) else f"{t['value']:.3g}"
        lines.append(f"{t['class']:<11} {t['option']:<23} {value:>6} {t['sMOTSA']:>7.2f} {t['MOTSA']:>7.2f} "
                     f"{t['MOTSP']:>7.2f} {t['TP']:>5} {t['FP']:>5} {t['FN']:>5} {t['IDS']:>4}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from segtrack.inference.tune import tune_checkpoint
    from segtrack.pipeline import StreamOptions
    from segtrack.tracking.config import OVERLAP_PRIORITIES

    out = Path(args.out)
    targets = [out] + ([Path(args.json)] if args.json else [])
    for path, flag in zip(targets, ("--out", "--json")):
        # Never over a file the run reads (the checkpoint, the tracker YAML it starts from, the seqmap).
        check_outside_inputs(path, [args.checkpoint, args.tracker, args.seqmap], what=flag)
        if path.exists() and not args.overwrite:
            raise FileExistsError(f"output {path} exists; pass --overwrite to replace it")
        if path.exists() and path.is_dir():
            raise CommandError(f"{path}: is a folder; expected a file name to write")
    if not Path(args.checkpoint).is_file():
        raise FileNotFoundError(f"--checkpoint {args.checkpoint}: file not found")
    bad = [v for v in args.overlap_priorities if v not in OVERLAP_PRIORITIES]
    if bad:
        raise CommandError(f"--overlap-priorities: expected some of {','.join(OVERLAP_PRIORITIES)}, got {bad[0]!r}")
    if not args.thresholds and not args.distances and not args.overlap_priorities and not args.low_thresholds:
        raise CommandError("--thresholds, --low-thresholds, --distances and --overlap-priorities are all empty: nothing to tune")
    device = checked_device(args.device)
    result = tune_checkpoint(
        args.checkpoint, args.root, args.seqmap, tracker_config=args.tracker, thresholds=args.thresholds,
        distances=args.distances, stream=StreamOptions(window=args.window, device=device, input_size=args.input_size),
        max_frames=args.max_frames, iou_rule=args.iou_rule, overlap_priorities=args.overlap_priorities,
        low_thresholds=args.low_thresholds,
    )
    header = (f"# segtrack tune: {args.checkpoint} on {args.root}"
              f"{' (' + str(args.seqmap) + ')' if args.seqmap else ''}, {result.frames} frames\n"
              f"# sMOTSA before -> after: " + ", ".join(f"{c} {result.before[c]:.2f} -> {result.after[c]:.2f}" for c in result.after) + "\n")
    atomic_write_text(out, header + result.config.to_yaml())
    if args.json:
        atomic_write_text(Path(args.json), json.dumps(result.to_dict(), indent=2) + "\n")
    print(format_trials(result))
    chosen = ", ".join(
        f"{name}: score_threshold {cc['score_threshold']}, low_score_threshold {cc['low_score_threshold']}, "
        f"max_embedding_distance {cc['max_embedding_distance']}"
        for name, cc in result.config.to_dict()["classes"].items()
    ) + f", overlap_priority {result.config.overlap_priority}"
    print(f"wrote {out} ({chosen}); sMOTSA on the tuning sequences: "
          + ", ".join(f"{c} {result.before[c]:.2f} -> {result.after[c]:.2f}" for c in result.after), file=sys.stdout)
    return 0
