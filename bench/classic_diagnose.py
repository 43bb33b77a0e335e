"""Where the classic tracker's misses and false positives come from, per sequence of a labelled split.

    python bench/classic_diagnose.py --root DATA --seqmap DATA/seqmaps/val.seqmap [--config YAML]
        [--set section.key=value ...] [--sheets DIR --sheet-frames 0,10,19] [--json FILE]

Runs the stages of :func:`segtrack.classic.track_classic_source` frame by frame (background,
blobs, classes, tracker) and compares each stage with the ground truth (IoU >= 0.5 as
``segtrack eval``; ignore regions left out). Every annotated object in every frame is

- ``found``: an output mask of its class matches it;
- ``wrong class``: an output mask matches it, of the other class;
- ``no foreground``: under a third of its pixels are foreground (the background holds it);
- ``merged``: the region over most of it also covers half of another object (twins, a car behind a car);
- ``partial``: its foreground is there but no region matches it (fragments, a region too large);
- ``tracker``: a region matches it but the tracker outputs none there (not confirmed yet, a merge split wrong).

Every output mask that matches no object is ``FP merged`` (covers two objects), ``FP part`` (a
piece of one), ``FP background`` (none). ``--sheets`` writes, for the given frames of each
sequence, one PNG: the frame, the foreground, the ground truth and the output side by side.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import yaml

from segtrack.classic import ClassicConfig, ClassicTracker
from segtrack.classic.blobs import clean_foreground
from segtrack.classic.regions import RegionFinder
from segtrack.classic.tracker import DelayedFrames
from segtrack.data import CAR, PEDESTRIAN, read_mots_txt, read_seqmap

sys.path.insert(0, str(Path(__file__).resolve().parent))
from classic_eval import merged  # noqa: E402

MISS_KINDS = ("found", "wrong class", "no foreground", "merged", "partial", "tracker")
FP_KINDS = ("FP merged", "FP part", "FP background")


def iou_matrix(a: list[np.ndarray], b: list[np.ndarray]) -> np.ndarray:
    """Mask IoU ``[len(a), len(b)]``."""
    out = np.zeros((len(a), len(b)))
    for i, x in enumerate(a):
        for j, y in enumerate(b):
            inter = np.logical_and(x, y).sum()
            if inter:
                out[i, j] = inter / np.logical_or(x, y).sum()
    return out


def cover_matrix(a: list[np.ndarray], b: list[np.ndarray]) -> np.ndarray:
    """Share ``[len(a), len(b)]`` of each mask of ``a`` inside each mask of ``b``."""
    out = np.zeros((len(a), len(b)))
    for i, x in enumerate(a):
        area = max(int(x.sum()), 1)
        for j, y in enumerate(b):
            out[i, j] = np.logical_and(x, y).sum() / area
    return out


def classify_frame(gt: list[tuple[int, np.ndarray]], regions: list[np.ndarray], fg: np.ndarray,
                   outputs: list[tuple[int, np.ndarray]]) -> Counter:
    """Counts of :data:`MISS_KINDS` and :data:`FP_KINDS` for one frame."""
    counts: Counter = Counter()
    gmasks = [m for _, m in gt]
    omasks = [m for _, m in outputs]
    out_iou = iou_matrix(gmasks, omasks)
    reg_iou = iou_matrix(gmasks, regions)
    gt_in_reg = cover_matrix(gmasks, regions)
    for i, (cls, mask) in enumerate(gt):
        matched = [j for j in range(len(outputs)) if out_iou[i, j] > 0.5]
        if matched:
            counts["found" if outputs[matched[0]][0] == cls else "wrong class"] += 1
            continue
        if fg[mask].mean() < 1 / 3:
            counts["no foreground"] += 1
        elif regions and reg_iou[i].max() > 0.5:
            counts["tracker"] += 1
        elif regions and gt_in_reg[i].max() > 0.5 and any(
                gt_in_reg[k, int(np.argmax(gt_in_reg[i]))] > 0.5 for k in range(len(gt)) if k != i):
            counts["merged"] += 1
        else:
            counts["partial"] += 1
    gt_in_out = cover_matrix(gmasks, omasks)
    for j in range(len(outputs)):
        if gt and out_iou[:, j].max() > 0.5:
            continue
        covered = int((gt_in_out[:, j] > 0.5).sum()) if gt else 0
        touched = bool(gt) and out_iou[:, j].max() > 0.05
        counts["FP merged" if covered >= 2 else "FP part" if touched else "FP background"] += 1
    return counts


def palette(ids: list[int]) -> dict[int, tuple[int, int, int]]:
    rng = np.random.default_rng(7)
    return {i: tuple(int(v) for v in rng.integers(60, 255, 3)) for i in ids}


def paint(shape: tuple[int, int], masks: list[tuple[int, np.ndarray]]) -> np.ndarray:
    canvas = np.zeros((*shape, 3), np.uint8)
    colours = palette(sorted({k for k, _ in masks}))
    for key, mask in masks:
        canvas[mask] = colours[key]
    return canvas


def diagnose_sequence(root: Path, name: str, last: int, cfg: ClassicConfig, sheet_frames: set[int],
                      sheets: Path | None) -> Counter:
    seq = read_mots_txt(root / "instances_txt" / f"{name}.txt")
    by_frame: dict[int, list] = {}
    for obj in seq.objects():
        by_frame.setdefault(obj.frame, []).append(obj)
    paths = [root / "image_02" / name / f"{k:06d}.png" for k in range(last + 1)]
    images = [cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2RGB) for p in paths]
    h, w = images[0].shape[:2]
    finder = RegionFinder(cfg, (h, w))
    finder.bootstrap(images[: cfg.background.bootstrap_frames])
    tracker = ClassicTracker(cfg.tracker)
    delay = DelayedFrames(tracker.lag)  # with tracker.backfill, outputs reach back n_init - 1 frames
    counts: Counter = Counter()

    def score(key: tuple[int, np.ndarray, list], tracked: list) -> None:
        nonlocal counts
        k, raw, blobs = key
        image = images[k]
        fg = cv2.resize(clean_foreground(raw, cfg.blobs), (w, h), interpolation=cv2.INTER_NEAREST).astype(bool)
        objs = by_frame.get(k, [])
        gt = [(o.class_id, o.decode().astype(bool)) for o in objs if o.class_id in (CAR, PEDESTRIAN)]
        outputs = [(int(t.class_id), t.mask) for t in tracked]
        counts += classify_frame(gt, [b.mask for b in blobs], fg, outputs)
        if sheets is not None and k in sheet_frames:
            gt_ids = [(o.obj_id, o.decode().astype(bool)) for o in objs]
            row = np.concatenate([
                image,
                np.repeat(fg[..., None].astype(np.uint8) * 255, 3, axis=2),
                paint((h, w), gt_ids),
                paint((h, w), [(t.track_id, t.mask) for t in tracked]),
            ], axis=1)
            sheets.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(sheets / f"{name}_{k:03d}.png"), cv2.cvtColor(row, cv2.COLOR_RGB2BGR))

    for k, image in enumerate(images):
        found = finder.find(image)
        tracked = tracker.update(image, found.blobs)
        for key, ready in delay.push((k, found.foreground, found.blobs), tracked, tracker.backfilled):
            score(key, ready)
    for key, ready in delay.flush():
        score(key, ready)
    return counts


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", required=True)
    parser.add_argument("--seqmap", required=True)
    parser.add_argument("--config", default=None)
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    parser.add_argument("--sheets", default=None, metavar="DIR")
    parser.add_argument("--sheet-frames", default="0,10,19")
    parser.add_argument("--json", default=None, metavar="FILE")
    args = parser.parse_args(argv)
    base = (yaml.safe_load(Path(args.config).read_text()) if args.config else None) or {}
    for item in args.set:
        key, _, value = item.partition("=")
        section, _, name = key.partition(".")
        if not name:
            parser.error(f"--set {item}: expected SECTION.KEY=VALUE")
        base = merged(base, {section: {name: yaml.safe_load(value)}})
    cfg = ClassicConfig.from_dict(base)
    frames = {int(v) for v in args.sheet_frames.split(",") if v}
    root = Path(args.root)
    total: Counter = Counter()
    rows = {}
    kinds = MISS_KINDS + FP_KINDS
    print(f"{'seq':<6} " + " ".join(f"{k[:13]:>13}" for k in kinds))
    for entry in read_seqmap(args.seqmap):
        counts = diagnose_sequence(root, entry.name, entry.last_frame, cfg, frames,
                                   Path(args.sheets) if args.sheets else None)
        rows[entry.name] = dict(counts)
        total += counts
        print(f"{entry.name:<6} " + " ".join(f"{counts[k]:>13}" for k in kinds), flush=True)
    print(f"{'all':<6} " + " ".join(f"{total[k]:>13}" for k in kinds))
    if args.json:
        Path(args.json).write_text(json.dumps({"sequences": rows, "all": dict(total)}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
