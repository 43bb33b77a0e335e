"""Wall time of segtrack's evaluator versus TrackEval, same inputs, same machine, as a ratio.

Inputs: the real KITTI MOTS val split (``../shared/data/kitti_mots`` or ``--data``) as ground
truth and a perturbed copy as results (a fifth of the masks dropped, some ids changed), both
written to a temporary folder in TrackEval's layout. Both tools compute HOTA, CLEAR and Identity
for car and pedestrian from the files; segtrack runs as ``segtrack eval`` does
(:func:`segtrack.metrics.evaluate_dirs`). Each is timed ``--repeats`` times; the best is kept.

    python bench/eval_speed.py [--json] [--repeats 3] [--workers N]
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from segtrack.data import MotsObject, MotsSequence, read_mots_txt, read_seqmap, write_seqmap  # noqa: E402
from segtrack.metrics import COUNT_KEYS, evaluate_dirs  # noqa: E402
from segtrack.metrics.evaluate import default_workers  # noqa: E402
from segtrack.metrics.reference import TRACKER, run_trackeval, write_trackeval_layout  # noqa: E402


def perturbed(seq: MotsSequence, rng: random.Random) -> MotsSequence:
    objects = []
    for o in seq.objects():
        if o.class_id == 10 or rng.random() < 0.2:
            continue
        new_id = o.obj_id + (50000 if (o.frame // 60) % 2 and o.obj_id % 4 == 0 else 0)
        objects.append(MotsObject(o.frame, new_id, o.class_id, o.height, o.width, o.rle))
    return MotsSequence.from_objects(seq.name, objects)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=str(REPO.parent / "shared" / "data" / "kitti_mots"))
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--workers", type=int, default=None,
                        help="segtrack processes (default: as segtrack eval chooses, see default_workers)")
    args = parser.parse_args()

    data = Path(args.data)
    entries = read_seqmap(data / "seqmaps" / "val.seqmap")
    lengths = {e.name: e.last_frame + 1 for e in entries}
    gt = {n: read_mots_txt(data / "instances_txt" / f"{n}.txt") for n in lengths}
    rng = random.Random(0)
    results = {n: perturbed(s, rng) for n, s in gt.items()}
    with tempfile.TemporaryDirectory() as tmp:
        gt_dir, trackers_dir = write_trackeval_layout(tmp, gt, results)
        seqmap = Path(tmp) / "val.seqmap"
        write_seqmap(seqmap, entries)
        res_dir = trackers_dir / TRACKER / "data"
        size = sum(p.stat().st_size for p in (gt_dir / "label_02").glob("*.txt")) + sum(p.stat().st_size for p in res_dir.glob("*.txt"))
        workers = default_workers(size) if args.workers is None else args.workers
        ours_s, theirs_s = float("inf"), float("inf")
        for _ in range(args.repeats):
            # Alternate the two so that load from other processes hits both alike.
            t0 = time.perf_counter()
            ours = evaluate_dirs(gt_dir / "label_02", res_dir, seqmap, workers=workers)
            ours_s = min(ours_s, time.perf_counter() - t0)
            t0 = time.perf_counter()
            theirs = run_trackeval(gt_dir, trackers_dir, lengths)
            theirs_s = min(theirs_s, time.perf_counter() - t0)
    # A speed-up only counts when the numbers agree (every combined entry, as the parity tests).
    differ = [
        f"{cls} {key}: segtrack {ours[cls][key]} TrackEval {theirs[cls][key]}"
        for cls in ("car", "pedestrian")
        for key in ours[cls]
        if (ours[cls][key] != theirs[cls][key] if key in COUNT_KEYS else abs(ours[cls][key] - theirs[cls][key]) > 1e-6)
    ]
    for line in differ:
        print(f"error: results differ: {line}", file=sys.stderr)
    out = {"segtrack_s": round(ours_s, 4), "trackeval_s": round(theirs_s, 4), "speedup": round(theirs_s / ours_s, 3)}
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"segtrack eval: {ours_s:.3f} s ({workers} process{'es' if workers > 1 else ''})   "
            f"TrackEval: {theirs_s:.3f} s   speedup: {theirs_s / ours_s:.2f}x"
        )
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
