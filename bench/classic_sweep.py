"""Coordinate ascent over the classic tracker's main knobs on labelled (training) sequences.

    python bench/classic_sweep.py --root DATA --seqmap DATA/seqmaps/train.seqmap [--config YAML]
        [--grid background.var_threshold=6,9,16 --grid tracker.n_init=1,2 ...] [--out best.yaml] [--json FILE]

Each knob in turn, in the order given: every value is scored (mean of car and pedestrian sMOTSA,
``segtrack eval``'s numbers) with the others at their current best, and the best value is kept
only when it beats the current score strictly. Prints one line per trial and the chosen values;
``--out`` writes the chosen config as YAML. Without ``--grid`` it sweeps :data:`DEFAULT_GRID`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from classic_eval import merged, score  # noqa: E402

DEFAULT_GRID = {
    "background.var_threshold": [6.0, 9.0, 16.0],
    "blobs.close_size": [3, 5, 7],
    "blobs.min_area": [20, 40, 80],
    "tracker.n_init": [1, 2],
    "classify.pedestrian_min_elongation": [1.3, 1.6, 2.0],
    "tracker.merge_overlap": [0.2, 0.3, 0.5],
}


def objective(report: dict) -> float:
    return 0.5 * (report["car"]["sMOTSA"] + report["pedestrian"]["sMOTSA"])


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
    grid = grid or DEFAULT_GRID
    config = (yaml.safe_load(Path(args.config).read_text()) if args.config else None) or {}
    report, _ = score(args.root, args.seqmap, config)
    best = objective(report)
    trials = [{"config": "start", "objective": best, "car": report["car"]["sMOTSA"], "pedestrian": report["pedestrian"]["sMOTSA"]}]
    print(f"start: mean sMOTSA {best:.2f} (car {report['car']['sMOTSA']:.2f}, pedestrian {report['pedestrian']['sMOTSA']:.2f})", flush=True)
    for key, values in grid.items():
        section, name = key.split(".", 1)
        chosen = None
        for value in values:
            candidate = merged(config, {section: {name: value}})
            report, fps = score(args.root, args.seqmap, candidate)
            value_score = objective(report)
            trials.append({"config": f"{key}={value}", "objective": value_score,
                           "car": report["car"]["sMOTSA"], "pedestrian": report["pedestrian"]["sMOTSA"]})
            print(f"{key}={value}: mean sMOTSA {value_score:.2f} (car {report['car']['sMOTSA']:.2f}, "
                  f"pedestrian {report['pedestrian']['sMOTSA']:.2f}), {fps:.0f} frames/s", flush=True)
            if value_score > best:
                best, chosen = value_score, candidate
        if chosen is not None:
            config = chosen
    print(f"chosen: {json.dumps(config)}  mean sMOTSA {best:.2f}")
    if args.out:
        Path(args.out).write_text(yaml.safe_dump(config, sort_keys=True))
    if args.json:
        Path(args.json).write_text(json.dumps(trials, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
