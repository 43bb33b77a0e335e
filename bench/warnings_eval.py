"""Driver warnings from estimated distances vs the same rules on the KITTI 3D labels (val split).

Ground-truth KITTI MOTS masks give the estimated depth and lateral offset of every linked track
(the configured estimator, smoothed); the labels' ``X, Z`` give the truth. Both streams go
through the same velocity filter and warning rules (``segtrack.geometry.behaviour``); an
estimated event is correct when a ground-truth event of the same track and kind overlaps it
(each widened by 5 frames). Precision and recall per kind; ``events`` counts ground-truth events.

    python bench/warnings_eval.py                 # val split, table
    python bench/warnings_eval.py --json          # {KIND: {"precision", "recall", "events", ...}}
    python bench/warnings_eval.py --out DIR       # also DIR/<seq>/warnings.json (estimated)
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from segtrack.data import read_seqmap  # noqa: E402
from segtrack.geometry.behaviour import write_warnings_json  # noqa: E402
from segtrack.geometry.behaviour_eval import score_warnings, sequence_warnings  # noqa: E402
from segtrack.geometry.config import GeometryConfig  # noqa: E402
from segtrack.geometry.evaluate import evaluate_distances  # noqa: E402

SHARED = REPO.parent / "shared" / "data"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mots", type=Path, default=SHARED / "kitti_mots", help="KITTI MOTS root (instances_txt/, seqmaps/)")
    parser.add_argument("--kitti-tracking", type=Path, default=SHARED / "kitti_tracking", help="root with calib/, label_02/, poses/")
    parser.add_argument("--split", default="val")
    parser.add_argument("--sequences", nargs="+", default=None)
    parser.add_argument("--config", type=Path, default=REPO / "configs" / "geometry" / "default.yaml")
    parser.add_argument("--out", type=Path, default=None, help="write <out>/<seq>/warnings.json of the estimated warnings")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    config = GeometryConfig.from_yaml(args.config)
    sequences = args.sequences or [e.name for e in read_seqmap(args.mots / "seqmaps" / f"{args.split}.seqmap")]
    _, records = evaluate_distances(args.mots, args.kitti_tracking, sequences, config)
    report = score_warnings(records, config)
    if args.out is not None:
        for seq in sequences:
            rows = [r for r in records if r.sequence == seq]
            write_warnings_json(args.out / seq / "warnings.json", seq, sequence_warnings(rows, config, estimated=True), config.warnings)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"{'kind':<14} {'precision':>9} {'recall':>7} {'events':>7} {'estimated':>9}")
    for kind, e in report.items():
        p = "-" if e["precision"] is None else f"{e['precision']:.3f}"
        r = "-" if e["recall"] is None else f"{e['recall']:.3f}"
        print(f"{kind:<14} {p:>9} {r:>7} {e['events']:>7} {e['estimated_events']:>9}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
