"""Distance accuracy: the monocular estimators on KITTI MOTS ground-truth masks vs the KITTI 3D labels.

Ground-truth masks isolate the geometry from the network. Every car and pedestrian mask of the
chosen split that links to a label line (``object_id = class * 1000 + track_id``) is measured
with the other masks of its frame; each estimator's depth is compared with the label's ``Z``.
Median and 90th-percentile relative error per class over objects closer than 40 m, and per
distance bin (0-10, 10-20, 20-40, 40+ m). The class priors and the smoothing were chosen on the
train split; val is the held-out score.

    python bench/distance_accuracy.py                 # val split, table
    python bench/distance_accuracy.py --json          # the report as JSON
    python bench/distance_accuracy.py --split train   # the split the priors were chosen on
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from segtrack.data import read_seqmap  # noqa: E402
from segtrack.geometry.config import GeometryConfig  # noqa: E402
from segtrack.geometry.evaluate import evaluate_distances, format_distance_table  # noqa: E402

SHARED = REPO.parent / "shared" / "data"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mots", type=Path, default=SHARED / "kitti_mots", help="KITTI MOTS root (instances_txt/, seqmaps/)")
    parser.add_argument("--kitti-tracking", type=Path, default=SHARED / "kitti_tracking", help="root with calib/, label_02/, poses/")
    parser.add_argument("--split", default="val", help="seqmap name under <mots>/seqmaps/ (default val)")
    parser.add_argument("--sequences", nargs="+", default=None, help="these sequences instead of the split's")
    parser.add_argument("--config", type=Path, default=REPO / "configs" / "geometry" / "default.yaml")
    parser.add_argument("--json", action="store_true", help="print the JSON report only")
    args = parser.parse_args(argv)
    config = GeometryConfig.from_yaml(args.config)
    sequences = args.sequences or [e.name for e in read_seqmap(args.mots / "seqmaps" / f"{args.split}.seqmap")]
    start = time.perf_counter()
    report, _ = evaluate_distances(args.mots, args.kitti_tracking, sequences, config)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(format_distance_table(report))
        print(f"{len(sequences)} sequences in {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
