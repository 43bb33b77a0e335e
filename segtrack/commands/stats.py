"""``segtrack stats``: frames, masks, tracks and mask/box pixel counts of MOTS annotations."""

from __future__ import annotations

import argparse
import json
import sys

from segtrack.data.dataset_index import MotsDatasetIndex
from segtrack.data.stats import dataset_stats, format_stats_table


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--annotations",
        required=True,
        metavar="DIR",
        help="folder of <seq>.txt files, or a dataset root holding instances_txt/ (or instances/ PNG maps)",
    )
    parser.add_argument(
        "--seqmap",
        metavar="FILE",
        help="seqmap '<seq> empty <first> <last>': sequences and frame ranges (default: every sequence found)",
    )
    parser.add_argument(
        "--frame-base",
        type=int,
        choices=(0, 1),
        default=0,
        help="first frame number in the files: 0 KITTI MOTS (default), 1 MOTSChallenge",
    )
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def run(args: argparse.Namespace) -> int:
    index = MotsDatasetIndex(args.annotations, args.seqmap, frame_base=args.frame_base)
    stats = dataset_stats(index)
    if args.json:
        json.dump(stats, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(format_stats_table(stats))
    return 0
