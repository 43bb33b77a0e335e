"""Coordinate ascent over the classic tracker's main knobs on labelled (training) sequences.

    python bench/classic_sweep.py --root DATA --seqmap DATA/seqmaps/train.seqmap [--config YAML]
        [--grid background.var_threshold=6,9,16 --grid tracker.n_init=1,2 ...] [--out best.yaml] [--json FILE]

The same search as ``segtrack tune --method classic`` (:func:`segtrack.classic.tune.sweep`): each
knob in turn, every value scored (mean of car and pedestrian sMOTSA, ``segtrack eval``'s numbers)
with the others at their current best, the best value kept only when it beats the current score
strictly. Prints one line per trial and the chosen values; ``--out`` writes the chosen config as
YAML. Without ``--grid`` it sweeps :data:`segtrack.classic.tune.DEFAULT_GRID`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import yaml

from segtrack.classic.tune import sweep
from segtrack.utils.atomic import atomic_write_text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", required=True)
    parser.add_argument("--seqmap", required=True)
    parser.add_argument("--config", default=None)
    parser.add_argument("--grid", action="append", default=[], metavar="SECTION.KEY=V1,V2,...")
    parser.add_argument("--out", default=None, help="write the chosen config here (YAML)")
    parser.add_argument("--json", default=None, help="write every trial here")
    args = parser.parse_args(argv)
    grid = {}
    for item in args.grid:
        key, _, values = item.partition("=")
        if "." not in key or not values:
            parser.error(f"--grid {item}: expected SECTION.KEY=V1,V2,...")
        grid[key] = [yaml.safe_load(v) for v in values.split(",")]
    config = (yaml.safe_load(Path(args.config).read_text()) if args.config else None) or {}
    result = sweep(args.root, args.seqmap, config, grid or None, log=lambda line: print(line, flush=True))
    print(f"chosen: {json.dumps(result.config)}  mean sMOTSA {result.start:.2f} -> {result.objective:.2f} "
          f"({result.frames} frames in {result.seconds:.0f} s)")
    if args.out:
        atomic_write_text(Path(args.out), yaml.safe_dump(result.config, sort_keys=True))
    if args.json:
        atomic_write_text(Path(args.json), json.dumps(result.to_dict(), indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
