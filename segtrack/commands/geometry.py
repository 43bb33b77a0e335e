"""``segtrack geometry eval``: distance, 3D tracking and warnings scored on the KITTI 3D labels.

The inputs are KITTI MOTS ground-truth masks (or any MOTS result files with the same ids) and
the KITTI tracking layout (``calib/``, ``label_02/``, ``poses/``); see docs/geometry.md.
"""

from __future__ import annotations

import argparse
import json
import sys

from segtrack.cli import CommandError
from segtrack.data import read_seqmap
from segtrack.geometry.config import GeometryConfig
from segtrack.geometry.evaluate import evaluate_distances, format_distance_table

TASKS = ("distance",)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="geometry_command", metavar="ACTION")
    sub.required = True
    ev = sub.add_parser("eval", help="score the geometry stages against the KITTI 3D labels", description="score the geometry stages against the KITTI 3D labels")
    ev.add_argument("--annotations", required=True, metavar="DIR", help="KITTI MOTS root (instances_txt/) or a folder of <seq>.txt files")
    ev.add_argument("--kitti-tracking", required=True, metavar="DIR", help="root with calib/<seq>.yaml, label_02/<seq>.txt, poses/<seq>.txt")
    ev.add_argument("--seqmap", metavar="FILE", help="sequences to score (seqmap lines '<seq> empty <first> <last>')")
    ev.add_argument("--sequences", nargs="+", metavar="SEQ", help="sequence names instead of a seqmap")
    ev.add_argument("--config", metavar="FILE", help="geometry YAML (default: the built-in values of configs/geometry/default.yaml)")
    ev.add_argument("--task", choices=TASKS, default="distance", help="what to score (default distance)")
    ev.add_argument("--json", action="store_true", help="print the JSON report instead of a table")


def run(args: argparse.Namespace) -> int:
    if bool(args.seqmap) == bool(args.sequences):
        raise CommandError("give exactly one of --seqmap FILE or --sequences SEQ ...")
    sequences = list(args.sequences) if args.sequences else [e.name for e in read_seqmap(args.seqmap)]
    config = GeometryConfig.from_yaml(args.config) if args.config else GeometryConfig()
    report, _ = evaluate_distances(args.annotations, args.kitti_tracking, sequences, config)
    if args.json:
        json.dump(report, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(format_distance_table(report))
    return 0
