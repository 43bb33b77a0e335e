"""Rendering speed of the built-in datasets, in frames per second.

    python bench/synth_speed.py [--json] [--full] [--scale 0.5]

- procedural: the demo's default dataset (4 sequences x 40 frames, 128x256).
- replay: one real sequence (0014 of the val split, 106 frames) at ``--scale``, or with ``--full``
  the whole official val split (9 sequences, 2,981 frames).

Baseline measured in the same run: writing the very same frames as PNG files (``write_frame``
alone: colour conversion, PNG encoding, file write). ``ratio_vs_png_write`` = total time / that
baseline's time, so it says how much rendering and annotation cost on top of the unavoidable I/O,
independently of how fast this machine is.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import cv2

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from segtrack.data import SeqmapEntry, read_seqmap, write_seqmap  # noqa: E402
from segtrack.synth import generate_procedural, render_replay  # noqa: E402
from segtrack.synth.layout import write_frame  # noqa: E402


def png_baseline(root: Path, scratch: Path) -> float:
    """Seconds to write ``root``'s frames again with ``write_frame`` (frames decoded beforehand)."""
    frames = []
    for p in sorted((root / "image_02").glob("*/*.png")):
        frames.append((p.parent.name, int(p.stem), cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2RGB)))
    start = time.perf_counter()
    for seq, frame, rgb in frames:
        write_frame(scratch, seq, frame, rgb)
    return time.perf_counter() - start


def measure(kind: str, make, tmp: Path) -> dict:
    start = time.perf_counter()
    root = make(tmp / kind)
    seconds = time.perf_counter() - start
    meta = json.loads((root / "synth.json").read_text())
    frames = sum(s["frames"] for s in meta["stats"].values())
    base = png_baseline(root, tmp / f"{kind}_png")
    return {
        "sequences": sorted(meta["stats"]),
        "frames": frames,
        "seconds": round(seconds, 3),
        "fps": round(frames / seconds, 2),
        "png_write_only_fps": round(frames / base, 2),
        "ratio_vs_png_write": round(seconds / base, 2),
        **({"rescued_one_pixel": sum(s["rescued_one_pixel"] for s in meta["stats"].values())} if kind == "replay" else {}),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--full", action="store_true", help="replay the whole val split instead of one sequence")
    ap.add_argument("--scale", type=float, default=0.5)
    ap.add_argument("--annotations", type=Path, default=REPO.parent / "shared" / "data" / "kitti_mots")
    args = ap.parse_args(argv)
    results: dict = {}
    with tempfile.TemporaryDirectory(prefix="synth_speed.") as tmp_name:
        tmp = Path(tmp_name)
        results["procedural"] = measure("procedural", lambda out: generate_procedural(out, 4, 40, 128, 256, seed=0), tmp)
        val = args.annotations / "seqmaps" / "val.seqmap"
        if val.is_file():
            entries = read_seqmap(val) if args.full else [SeqmapEntry("0014", 0, 105)]
            write_seqmap(tmp / "bench.seqmap", entries)
            results["replay"] = measure(
                "replay", lambda out: render_replay(args.annotations, tmp / "bench.seqmap", out, scale=args.scale, seed=0), tmp
            )
            results["replay"]["scale"] = args.scale
        else:
            results["replay"] = {"skipped": f"no KITTI MOTS annotations at {args.annotations}"}
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        for kind, r in results.items():
            if "skipped" in r:
                print(f"{kind}: skipped ({r['skipped']})")
            else:
                print(f"{kind}: {r['frames']} frames in {r['seconds']:.1f} s = {r['fps']:.1f} frames/s "
                      f"({r['ratio_vs_png_write']:.2f}x the time of writing the same PNGs alone)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
