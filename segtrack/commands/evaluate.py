"""``segtrack eval``: score tracker results against ground truth (CLEAR-MOTS, HOTA, IDF1)."""

from __future__ import annotations

import argparse
import sys

from segtrack.metrics import EVAL_CLASSES, IOU_RULES, evaluate_dirs, format_table, to_json
from segtrack.utils.argtypes import positive_int
from segtrack.utils.atomic import atomic_write_text


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--gt", required=True, help="folder of <seq>.txt, or a dataset root holding instances_txt/")
    parser.add_argument("--results", required=True, help="folder of <seq>.txt result files, one per seqmap sequence")
    parser.add_argument("--seqmap", required=True, help="seqmap file: '<seq> empty <first_frame> <last_frame>' per line")
    parser.add_argument("--classes", nargs="+", default=list(EVAL_CLASSES), choices=EVAL_CLASSES, help="classes to score")
    parser.add_argument("--iou-rule", default="trackeval", choices=IOU_RULES,
                        help="match at IoU >= 0.5 (trackeval, default) or IoU > 0.5 (mots_tools)")
    parser.add_argument("--json", action="store_true", help="print the report as JSON instead of a table")
    parser.add_argument("--output", help="also write the JSON report to this file (atomically)")
    parser.add_argument("--allow-missing", action="store_true", help="score a missing results file as empty results")
    parser.add_argument("--frame-base", type=int, choices=(0, 1), default=0,
                        help="first frame number in the files: 0 for KITTI MOTS, 1 for MOTSChallenge")
    parser.add_argument("--workers", type=positive_int, default=None,
                        help="processes over sequences (default: 2 when the input is large and a second core is idle, else 1)")


def run(args: argparse.Namespace) -> int:
    report = evaluate_dirs(
        args.gt, args.results, args.seqmap, classes=args.classes, iou_rule=args.iou_rule,
        allow_missing=args.allow_missing, frame_base=args.frame_base, workers=args.workers,
    )
    text = to_json(report)
    if args.output:
        atomic_write_text(args.output, text)
    sys.stdout.write(text if args.json else format_table(report) + "\n")
    return 0
