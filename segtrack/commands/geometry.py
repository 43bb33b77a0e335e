"""``segtrack geometry eval``: distance, 3D tracking and warnings scored on the KITTI 3D labels.

The inputs are KITTI MOTS ground-truth masks (or any MOTS files whose ids are ``class * 1000 +
track_id`` of the labels) and the KITTI tracking layout (``calib/``, ``label_02/``, ``poses/``).
``--task distance`` scores the depth estimators, ``tracking`` the 3D tracker on noisy label
detections, ``warnings`` the driver warnings; ``all`` prints the three reports under one key each.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from segtrack.cli import CommandError
from segtrack.data import read_seqmap
from segtrack.geometry.behaviour import write_warnings_json
from segtrack.geometry.behaviour_eval import score_warnings, sequence_warnings
from segtrack.geometry.config import GeometryConfig
from segtrack.geometry.evaluate import evaluate_distances, format_distance_table
from segtrack.geometry.oracle3d import OracleNoise, default_options, ground_truth_sequences, noisy_detections, run_option, score_option
from segtrack.geometry.sequence import load_sequence_geometry
from segtrack.utils.argtypes import number_list

TASKS = ("distance", "tracking", "warnings", "all")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="geometry_command", metavar="ACTION")
    sub.required = True
    ev = sub.add_parser("eval", help="score the geometry stages against the KITTI 3D labels", description="score the geometry stages against the KITTI 3D labels")
    ev.add_argument("--annotations", required=True, metavar="DIR", help="KITTI MOTS root (instances_txt/) or a folder of <seq>.txt files")
    ev.add_argument("--kitti-tracking", required=True, metavar="DIR", help="root with calib/<seq>.yaml, label_02/<seq>.txt, poses/<seq>.txt")
    ev.add_argument("--seqmap", metavar="FILE", help="sequences to score (seqmap lines '<seq> empty <first> <last>')")
    ev.add_argument("--sequences", nargs="+", metavar="SEQ", help="sequence names instead of a seqmap")
    ev.add_argument("--config", metavar="FILE", help="geometry YAML (default: the built-in values, as in configs/geometry/default.yaml)")
    ev.add_argument("--task", choices=TASKS, default="distance", help="what to score (default distance)")
    ev.add_argument("--noise", type=number_list, default=[0.0, 0.5, 1.0], metavar="LEVELS", help="tracking: noise levels, comma-separated (default 0,0.5,1)")
    ev.add_argument("--seed", type=int, default=0, help="tracking: seed of the detection noise")
    ev.add_argument("--out", metavar="DIR", help="warnings: write DIR/<seq>/warnings.json")
    ev.add_argument("--json", action="store_true", help="print the JSON report instead of a table")


def _tracking_report(kitti_tracking: str, sequences: list[str], config: GeometryConfig, levels: list[float], seed: int) -> dict:
    geometry = [load_sequence_geometry(kitti_tracking, s) for s in sequences]
    options = default_options(config.tracking)
    report: dict = {"options": {name: {} for name in options}}
    for level in levels:
        dets = [noisy_detections(g.name, g.labels, g.camera, len(g.poses), level, OracleNoise(), seed) for g in geometry]
        for name, option in options.items():
            per_seq, seconds = [], 0.0
            for g, d in zip(geometry, dets):
                tracks, spent = run_option(option, d, g.poses)
                per_seq.append((ground_truth_sequences(g.name, g.labels, len(g.poses)), tracks))
                seconds += spent
            report["options"][name][str(level)] = score_option(per_seq, seconds, sum(len(g.poses) for g in geometry))
    return report


def run(args: argparse.Namespace) -> int:
    if bool(args.seqmap) == bool(args.sequences):
        raise CommandError("give exactly one of --seqmap FILE or --sequences SEQ ...")
    if args.out and args.task not in ("warnings", "all"):
        raise CommandError("--out writes warnings.json: use it with --task warnings or all")
    sequences = list(args.sequences) if args.sequences else [e.name for e in read_seqmap(args.seqmap)]
    config = GeometryConfig.from_yaml(args.config) if args.config else GeometryConfig()
    reports: dict = {}
    records = None
    if args.task in ("distance", "warnings", "all"):
        distance, records = evaluate_distances(args.annotations, args.kitti_tracking, sequences, config)
        if args.task != "warnings":
            reports["distance"] = distance
    if args.task in ("tracking", "all"):
        reports["tracking"] = _tracking_report(args.kitti_tracking, sequences, config, args.noise, args.seed)
    if args.task in ("warnings", "all"):
        reports["warnings"] = score_warnings(records, config)
        if args.out:
            for seq in sequences:
                rows = [r for r in records if r.sequence == seq]
                write_warnings_json(Path(args.out) / seq / "warnings.json", seq, sequence_warnings(rows, config, estimated=True), config.warnings)
    if args.json:
        json.dump(reports if args.task == "all" else next(iter(reports.values())), sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    if "distance" in reports:
        print(format_distance_table(reports["distance"]))
    if "tracking" in reports:
        print(f"{'option':<16} {'noise':>5} {'MOTA car':>9} {'MOTA ped':>9} {'HOTA car':>9} {'HOTA ped':>9} {'IDS car':>8} {'IDS ped':>8} {'fps':>8}")
        for name, levels in reports["tracking"]["options"].items():
            for level, e in levels.items():
                print(f"{name:<16} {level:>5} {e['MOTA_car']:>9.3f} {e['MOTA_pedestrian']:>9.3f} {e['HOTA_car']:>9.3f} {e['HOTA_pedestrian']:>9.3f} {e['IDS_car']:>8} {e['IDS_pedestrian']:>8} {e['fps']:>8.0f}")
    if "warnings" in reports:
        print(f"{'warning':<14} {'precision':>9} {'recall':>7} {'events':>7} {'estimated':>9}")
        for kind, e in reports["warnings"].items():
            p = "-" if e["precision"] is None else f"{e['precision']:.3f}"
            r = "-" if e["recall"] is None else f"{e['recall']:.3f}"
            print(f"{kind:<14} {p:>9} {r:>7} {e['events']:>7} {e['estimated_events']:>9}")
    return 0
