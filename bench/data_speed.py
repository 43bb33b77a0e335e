"""Data-layer throughput: window dataset at full KITTI resolution, and RLE decoding.

1. Windows per second of :class:`MotsWindowDataset` (T frames, 375x1242, with augmentation), on
   random PNG frames written to a temporary folder next to the real annotations of one real
   sequence. Baseline measured in the same run: reading the same frames with ``cv2.imread`` alone
   (the I/O floor); the ratio says what decoding masks, augmenting and building targets cost on top.
2. RLE decode rate (masks per second) over the real val split, decoding each frame's masks in one
   pycocotools call as the dataset does. Baseline: one call per mask; ratio = batched / per mask.

    .venv/bin/python bench/data_speed.py [--json] [--frames 24] [--windows 16] [--window 8]

Needs ``../shared/data/kitti_mots`` (or ``--kitti DIR``). Prints the numbers; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from segtrack.data import MotsSequence, SeqmapEntry, read_mots_txt, read_seqmap, write_mots_txt, write_seqmap  # noqa: E402
from segtrack.data.augment import WindowAugment  # noqa: E402
from segtrack.data.coco_rle import decode_rles  # noqa: E402
from segtrack.data.window_dataset import MotsWindowDataset  # noqa: E402


def build_dataset(root: Path, seq: MotsSequence, frames: int, seed: int = 0) -> None:
    """Random RGB frames of the sequence's size plus its real annotations of frames < ``frames``."""
    h, w = seq.image_size or (375, 1242)
    rng = np.random.default_rng(seed)
    img_dir = root / "image_02" / seq.name
    img_dir.mkdir(parents=True)
    # Smooth noise compresses like a photo would (pure noise would make PNG decoding unrealistically slow).
    for f in range(frames):
        small = rng.integers(0, 256, (h // 8 + 1, w // 8 + 1, 3), dtype=np.uint8)
        image = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
        image = cv2.add(image, rng.integers(0, 16, (h, w, 3), dtype=np.uint8))
        cv2.imwrite(str(img_dir / f"{f:06d}.png"), image)
    write_mots_txt(root / "instances_txt" / f"{seq.name}.txt", [o for o in seq.objects() if o.frame < frames])
    write_seqmap(root / "bench.seqmap", [SeqmapEntry(seq.name, 0, frames - 1)])


def bench_windows(root: Path, window: int, n_windows: int, augment: WindowAugment | None) -> float:
    ds = MotsWindowDataset(root, root / "bench.seqmap", window=window, augment=augment)
    count = min(n_windows, len(ds))
    ds[0]  # warm caches (annotation parse, first image decode)
    start = time.perf_counter()
    masks = 0
    for i in range(count):
        _, targets, _ = ds[i]
        masks += sum(int(t["masks"].shape[0]) for t in targets)
    elapsed = time.perf_counter() - start
    return count / elapsed


def bench_raw_reads(root: Path, name: str, window: int, n_windows: int, frames: int) -> float:
    img_dir = root / "image_02" / name
    count = min(n_windows, frames - window + 1)
    start = time.perf_counter()
    for i in range(count):
        for f in range(i, i + window):
            image = cv2.imread(str(img_dir / f"{f:06d}.png"), cv2.IMREAD_COLOR)
            assert image is not None
    return count / (time.perf_counter() - start)


def bench_decode(kitti: Path) -> dict[str, float]:
    entries = read_seqmap(kitti / "seqmaps" / "val.seqmap")
    frames = []
    for e in entries:
        seq = read_mots_txt(kitti / "instances_txt" / f"{e.name}.txt", validate=False)
        frames.extend([o.rle_dict for o in objs] for objs in seq.frames.values())
    total = sum(len(f) for f in frames)
    start = time.perf_counter()
    for rles in frames:
        decode_rles(rles)
    batched = time.perf_counter() - start
    start = time.perf_counter()
    for rles in frames:
        for rle in rles:
            decode_rles([rle])
    single = time.perf_counter() - start
    return {
        "masks": total,
        "masks_per_s_batched": total / batched,
        "masks_per_s_single": total / single,
        "ratio_batched_vs_single": single / batched,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kitti", type=Path, default=REPO.parent / "shared" / "data" / "kitti_mots")
    parser.add_argument("--sequence", default="0002", help="real sequence whose annotations to use (375x1242)")
    parser.add_argument("--frames", type=int, default=24, help="frames to generate")
    parser.add_argument("--windows", type=int, default=16, help="windows to time")
    parser.add_argument("--window", type=int, default=8, help="frames per window")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if not (args.kitti / "instances_txt").is_dir():
        print(f"data_speed: real KITTI MOTS annotations not found at {args.kitti}", file=sys.stderr)
        return 2
    cv2.setNumThreads(1)  # one core per loader worker, as in training
    seq = read_mots_txt(args.kitti / "instances_txt" / f"{args.sequence}.txt")
    result: dict[str, object] = {"sequence": args.sequence, "image_size": list(seq.image_size or ()), "window": args.window}
    with tempfile.TemporaryDirectory(prefix="segtrack_bench_") as tmp:
        root = Path(tmp)
        build_dataset(root, seq, args.frames)
        raw = bench_raw_reads(root, args.sequence, args.window, args.windows, args.frames)
        plain = bench_windows(root, args.window, args.windows, None)
        aug = bench_windows(root, args.window, args.windows, WindowAugment(seed=0))
    result["windows"] = {
        "windows_per_s_augmented": aug,
        "windows_per_s_plain": plain,
        "windows_per_s_raw_imread_baseline": raw,
        "ratio_augmented_vs_raw": raw / aug,
        "ratio_plain_vs_raw": raw / plain,
    }
    result["rle_decode_val"] = bench_decode(args.kitti)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        w, d = result["windows"], result["rle_decode_val"]
        print(f"window dataset, seq {args.sequence} {seq.image_size}, T={args.window}:")
        print(f"  augmented {w['windows_per_s_augmented']:.2f} windows/s, plain {w['windows_per_s_plain']:.2f}, "
              f"raw imread {w['windows_per_s_raw_imread_baseline']:.2f} "
              f"(augmented takes {w['ratio_augmented_vs_raw']:.2f}x the raw read time)")
        print(f"RLE decode over val ({d['masks']} masks): {d['masks_per_s_batched']:.0f} masks/s batched per frame, "
              f"{d['masks_per_s_single']:.0f} one by one (speed ratio batched/single {d['ratio_batched_vs_single']:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
