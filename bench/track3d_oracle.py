"""3D tracking oracle: the 3D tracker on noisy detections made from the KITTI 3D labels (val split).

Kalman vs particle filter, with and without ego-motion compensation (poses), on the same seeded
detections (``segtrack.geometry.oracle3d`` describes the noise; a level multiplies the drop and
false-positive rates and the position noise). CLEAR-MOT with a 2 m match distance and HOTA per
class, ID switches, tracker frames/s.

    python bench/track3d_oracle.py                    # val split, levels 0 0.5 1, table
    python bench/track3d_oracle.py --json             # {"options": {NAME: {NOISE: {...}}}}
    python bench/track3d_oracle.py --sequences 0014 --noise 1
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from segtrack.data import read_seqmap  # noqa: E402
from segtrack.geometry.config import GeometryConfig  # noqa: E402
from segtrack.geometry.oracle3d import OracleNoise, default_options, ground_truth_sequences, noisy_detections, run_option, score_option  # noqa: E402
from segtrack.geometry.sequence import load_sequence_geometry  # noqa: E402

SHARED = REPO.parent / "shared" / "data"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mots", type=Path, default=SHARED / "kitti_mots", help="KITTI MOTS root (for seqmaps/)")
    parser.add_argument("--kitti-tracking", type=Path, default=SHARED / "kitti_tracking", help="root with calib/, label_02/, poses/")
    parser.add_argument("--split", default="val")
    parser.add_argument("--sequences", nargs="+", default=None)
    parser.add_argument("--noise", nargs="+", type=float, default=[0.0, 0.5, 1.0], help="noise levels")
    parser.add_argument("--options", nargs="+", default=None, help="tracker options (default all)")
    parser.add_argument("--config", type=Path, default=REPO / "configs" / "geometry" / "default.yaml")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    config = GeometryConfig.from_yaml(args.config)
    options = default_options(config.tracking)
    names = args.options or list(options)
    for name in names:
        if name not in options:
            parser.error(f"--options: unknown option {name!r}; expected some of {', '.join(options)}")
    entries = read_seqmap(args.mots / "seqmaps" / f"{args.split}.seqmap")
    sequences = args.sequences or [e.name for e in entries]
    geometry = {s: load_sequence_geometry(args.kitti_tracking, s) for s in sequences}
    report: dict = {"options": {name: {} for name in names}}
    noise = OracleNoise()
    for level in args.noise:
        dets = {}
        for s, geo in geometry.items():
            frames = len(geo.poses)
            dets[s] = noisy_detections(s, geo.labels, geo.camera, frames, level, noise, args.seed)
        for name in names:
            per_seq, seconds, frames = [], 0.0, 0
            for s, geo in geometry.items():
                tracks, spent = run_option(options[name], dets[s], geo.poses)
                per_seq.append((ground_truth_sequences(s, geo.labels, len(geo.poses)), tracks))
                seconds += spent
                frames += len(geo.poses)
            report["options"][name][str(level)] = score_option(per_seq, seconds, frames)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"{'option':<16} {'noise':>5} {'MOTA car':>9} {'MOTA ped':>9} {'HOTA car':>9} {'HOTA ped':>9} {'IDS car':>8} {'IDS ped':>8} {'fps':>8}")
    for name, levels in report["options"].items():
        for level, e in levels.items():
            print(
                f"{name:<16} {level:>5} {e['MOTA_car']:>9.3f} {e['MOTA_pedestrian']:>9.3f} {e['HOTA_car']:>9.3f} "
                f"{e['HOTA_pedestrian']:>9.3f} {e['IDS_car']:>8} {e['IDS_pedestrian']:>8} {e['fps']:>8.0f}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
