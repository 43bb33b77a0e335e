"""``segtrack tune``: pick the tracker's per-class score thresholds (and optionally the low-score
thresholds of ByteTrack's second association) and embedding distances for a
trained checkpoint on labelled sequences, and write them as a tracker YAML for ``segtrack track``.

    segtrack tune --checkpoint ckpt --root DATA --seqmap DATA/seqmaps/train.seqmap --out tracker.yaml
    segtrack track --checkpoint ckpt --tracker tracker.yaml --source DATA --seqmap DATA/seqmaps/val.seqmap --out runs/val

Tune on training sequences, report on held-out ones (see :mod:`segtrack.inference.tune`).

``--method classic`` tunes the fixed-camera tracker instead (no checkpoint): coordinate ascent
over its main knobs (``--grid section.key=v1,v2``, default :data:`segtrack.classic.tune.DEFAULT_GRID`)
from ``--config`` (default: the built-in defaults), and writes the best classic YAML for
``segtrack track --method classic --config``:

    segtrack tune --method classic --root DATA --seqmap DATA/seqmaps/train.seqmap --out classic.yaml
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


#: The options only --method network reads, with their defaults (filled by add_arguments).
_NETWORK_DEFAULTS: dict = {}
_NETWORK_ONLY = ("checkpoint", "tracker", "thresholds", "low_thresholds", "distances", "overlap_priorities", "window",
                 "device", "input_size", "iou_rule")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from segtrack.inference.tune import DEFAULT_DISTANCES, DEFAULT_THRESHOLDS

    parser.add_argument("--method", choices=("network", "classic"), default="network",
                        help="network (default: thresholds of a trained checkpoint's tracker) or classic (the main "
                             "knobs of the fixed-camera tracker, no checkpoint; see --config and --grid)")
    parser.add_argument("--checkpoint", metavar="CKPT", help="segtrack checkpoint (.ckpt) written by training "
                        "(required with --method network)")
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
    parser.add_argument("--config", metavar="YAML", default=None,
                        help="--method classic: the classic config to start from (default: the built-in defaults)")
    parser.add_argument("--grid", action="append", default=[], metavar="SECTION.KEY=V1,V2",
                        help="--method classic: a knob and its candidate values (repeatable; default: the main knobs, "
                             "see segtrack.classic.tune.DEFAULT_GRID)")
    _NETWORK_DEFAULTS.update({name: parser.get_default(name) for name in _NETWORK_ONLY})


def format_trials(result) -> str:
    lines = [f"{'class':<11} {'option':<23} {'value':>6} {'sMOTSA':>7} {'MOTSA':>7} {'MOTSP':>7} {'TP':>5} {'FP':>5} {'FN':>5} {'IDS':>4}"]
    for t in result.trials:
        value = t["value"] if isinstance(t["value"], str) else f"{t['value']:.3g}"
        lines.append(f"{t['class']:<11} {t['option']:<23} {value:>6} {t['sMOTSA']:>7.2f} {t['MOTSA']:>7.2f} "
                     f"{t['MOTSP']:>7.2f} {t['TP']:>5} {t['FP']:>5} {t['FN']:>5} {t['IDS']:>4}")
    return "\n".join(lines)


def parse_grid(items: list[str]) -> dict[str, list]:
    """``--grid section.key=v1,v2`` values (YAML scalars) by key; a malformed item is a ``CommandError``."""
    import yaml

    grid: dict[str, list] = {}
    for item in items:
        key, _, values = item.partition("=")
        if "." not in key or not values:
            raise CommandError(f"--grid {item}: expected SECTION.KEY=V1,V2,...")
        try:
            grid[key] = [yaml.safe_load(v) for v in values.split(",") if v != ""]
        except yaml.YAMLError as err:
            raise CommandError(f"--grid {item}: a value is not a YAML scalar ({err})") from None
    return grid


def run_classic(args: argparse.Namespace) -> int:
    """``--method classic``: coordinate ascent over the classic tracker's knobs; writes the best YAML."""
    import yaml

    from segtrack.classic.config import ClassicConfig
    from segtrack.classic.tune import DEFAULT_GRID, sweep

    given = [f"--{name.replace('_', '-')}" for name, default in _NETWORK_DEFAULTS.items() if getattr(args, name) != default]
    if given:
        raise CommandError(f"{', '.join(given)}: network options; --method classic tunes without a checkpoint "
                           "(use --config and --grid)")
    out = Path(args.out)
    targets = [out] + ([Path(args.json)] if args.json else [])
    for path, flag in zip(targets, ("--out", "--json")):
        check_outside_inputs(path, [args.config, args.seqmap], what=flag)
        if path.exists() and not args.overwrite:
            raise FileExistsError(f"output {path} exists; pass --overwrite to replace it")
        if path.exists() and path.is_dir():
            raise CommandError(f"{path}: is a folder; expected a file name to write")
    base = ClassicConfig.from_yaml(args.config).to_dict() if args.config else {}
    grid = parse_grid(args.grid) or DEFAULT_GRID
    result = sweep(args.root, args.seqmap, base, grid, max_frames=args.max_frames, log=print)
    chosen = ClassicConfig.from_dict(result.config)
    header = (f"# segtrack tune --method classic on {args.root}"
              f"{' (' + str(args.seqmap) + ')' if args.seqmap else ''}, {len(result.trials)} trials, {result.frames} frames\n"
              f"# mean of car and pedestrian sMOTSA: start {result.start:.2f} -> chosen {result.objective:.2f}\n")
    atomic_write_text(out, header + yaml.safe_dump(chosen.to_dict(), sort_keys=False))
    if args.json:
        atomic_write_text(Path(args.json), json.dumps(result.to_dict(), indent=2) + "\n")
    changed = {k: v for k, v in _flat(result.config).items() if _flat(base).get(k, _flat(ClassicConfig().to_dict()).get(k)) != v}
    print(f"wrote {out}; changed from the start: {changed or 'nothing'}; mean sMOTSA {result.start:.2f} -> {result.objective:.2f}")
    return 0


def _flat(config: dict) -> dict:
    return {f"{s}.{k}": v for s, values in config.items() for k, v in values.items()}


def run(args: argparse.Namespace) -> int:
    if getattr(args, "method", "network") == "classic":
        return run_classic(args)
    if not args.checkpoint:
        raise CommandError("--checkpoint is required (with --method network, the default)")
    return run_network(args)


def run_network(args: argparse.Namespace) -> int:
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
