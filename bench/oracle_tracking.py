"""Oracle tracking benchmark: the tracker on noisy detections made from real KITTI MOTS val ground truth.

Every ground-truth object of a frame becomes a detection, then controlled noise is applied:

- dropped detections (probability ``drop``),
- masks eroded or dilated by one 3x3 step (probability ``morph``, half each),
- association vector = a random per-track code (unit norm on average) + Gaussian noise of
  total scale ``embedding`` (per component ``embedding / sqrt(D)``),
- false positives: ``Poisson(fp)`` random elliptic masks per frame, each with a fresh code.

A noise *level* ``n`` multiplies all four base rates (``--drop --morph --embedding --fp``), so
level 0 is perfect detections with perfect vectors. The same detections (fixed seed per
sequence and level) go to every tracker option, so differences come from the tracker alone.
Results are scored with ``segtrack.metrics.evaluate`` (sMOTSA and IDS per class); tracker fps
counts only ``Tracker.update`` calls. Masks reach the tracker as box crops decoded straight from
the RLE (:func:`segtrack.tracking.decode_rle`), as a detector pasting into its boxes hands them over.

    python bench/oracle_tracking.py                  # 3 val sequences, levels 0 0.5 1
    python bench/oracle_tracking.py --full --json    # all 9 val sequences
    python bench/oracle_tracking.py --out /tmp/oracle  # also the track files, to diff two versions
    python bench/oracle_tracking.py --clock cpu      # fps from CPU time (a loaded, shared machine)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
from pycocotools import mask as mask_utils

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from segtrack.data import CAR, PEDESTRIAN, MotsSequence, read_mots_txt, read_seqmap, write_mots_txt  # noqa: E402
from segtrack.tracking import FrameDetections, Tracker, TrackerConfig, decode_rle, tracked_to_mots  # noqa: E402

DEFAULT_DATA = REPO.parent / "shared" / "data" / "kitti_mots"
# The three shortest val sequences keep the default run to a few minutes on 2 cores.
DEFAULT_SEQUENCES = ("0014", "0016", "0002")
EMBEDDING_DIM = 128


def _options() -> dict[str, Callable[[TrackerConfig], TrackerConfig]]:
    """Tracker variants compared, each a change of the Track R-CNN default."""
    r = dataclasses.replace
    return {
        "default": lambda c: c,
        "ema": lambda c: r(c, embedding_update="ema", ema_momentum=0.9),
        "kalman": lambda c: r(c, kalman=True, motion_weight=0.2),
        "nsa": lambda c: r(c, kalman=True, motion_weight=0.2, nsa=True),
        "cascade": lambda c: r(c, matching="cascade"),
        "n_init=2": lambda c: r(c, n_init=2),
        "mask-iou": lambda c: r(c, mask_iou_weight=0.3),
    }


@dataclass(frozen=True)
class Noise:
    drop: float
    morph: float
    embedding: float
    fp: float

    def scaled(self, level: float) -> "Noise":
        return Noise(min(self.drop * level, 1.0), min(self.morph * level, 1.0), self.embedding * level, self.fp * level)


@dataclass
class OracleFrame:
    """Detections of one frame kept as RLE (a decoded val sequence would not fit in memory)."""

    rles: list[dict]
    boxes: np.ndarray  # float32 [N, 4]
    labels: np.ndarray  # int64 [N]
    scores: np.ndarray  # float32 [N]
    embeddings: np.ndarray  # float32 [N, D]

    def decode(self, height: int, width: int) -> FrameDetections:
        """The frame's detections, masks decoded straight into their box crops (as a detector
        that pastes its masks into their boxes hands them over)."""
        if not self.rles:
            return FrameDetections.empty(height, width, EMBEDDING_DIM)
        crops = [decode_rle(rle) for rle in self.rles]
        return FrameDetections(self.boxes, self.labels, self.scores, crops, self.embeddings)


def _box(rle: dict) -> np.ndarray:
    """Tight x1y1x2y2 box of an RLE mask (from the runs: no decoding)."""
    x, y, w, h = mask_utils.toBbox(rle).tolist()
    return np.array([x, y, x + w, y + h], np.float32)


def make_oracle_detections(gt: MotsSequence, num_frames: int, noise: Noise, seed: int) -> list[OracleFrame]:
    """Noisy detections for frames ``0..num_frames-1`` of ``gt`` (see the module docstring)."""
    rng = np.random.default_rng(seed)
    height, width = gt.image_size or (375, 1242)
    codes: dict[int, np.ndarray] = {}
    kernel = np.ones((3, 3), np.uint8)
    emb_sigma = noise.embedding / np.sqrt(EMBEDDING_DIM)
    frames: list[OracleFrame] = []

    def code() -> np.ndarray:
        return rng.normal(0.0, 1.0 / np.sqrt(EMBEDDING_DIM), EMBEDDING_DIM)

    for t in range(num_frames):
        rles, boxes, labels, embs = [], [], [], []
        for obj in gt.frames.get(t, []):
            if obj.is_ignore or rng.random() < noise.drop:
                continue
            rle = obj.rle_dict
            if rng.random() < noise.morph:
                op = cv2.erode if rng.random() < 0.5 else cv2.dilate
                morphed = op(obj.decode(), kernel)
                if morphed.any():  # a 1-px-wide mask can vanish under erosion: keep it then
                    rle = mask_utils.encode(np.asfortranarray(morphed))
            if obj.obj_id not in codes:
                codes[obj.obj_id] = code()
            rles.append(rle)
            boxes.append(_box(rle))
            labels.append(obj.class_id)
            embs.append(codes[obj.obj_id] + rng.normal(0.0, emb_sigma, EMBEDDING_DIM))
        for _ in range(rng.poisson(noise.fp)):
            mask = np.zeros((height, width), np.uint8)
            axes = (int(rng.integers(5, 60)), int(rng.integers(5, 60)))
            centre = (int(rng.integers(0, width)), int(rng.integers(0, height)))
            cv2.ellipse(mask, centre, axes, 0.0, 0.0, 360.0, 1, -1)
            rle = mask_utils.encode(np.asfortranarray(mask))
            rles.append(rle)
            boxes.append(_box(rle))
            labels.append(CAR if rng.random() < 0.7 else PEDESTRIAN)
            embs.append(code() + rng.normal(0.0, emb_sigma, EMBEDDING_DIM))
        n = len(rles)
        frames.append(
            OracleFrame(
                rles=rles,
                boxes=np.array(boxes, np.float32).reshape(n, 4),
                labels=np.array(labels, np.int64),
                # Above both class thresholds (0.85 / 0.94): the oracle tests association, not scoring.
                scores=rng.uniform(0.95, 1.0, n).astype(np.float32),
                embeddings=np.array(embs, np.float32).reshape(n, EMBEDDING_DIM),
            )
        )
    return frames


CLOCKS: dict[str, Callable[[], float]] = {"wall": time.perf_counter, "cpu": time.process_time}


def run_tracker(
    config: TrackerConfig, name: str, frames: list[OracleFrame], height: int, width: int, clock: str = "wall"
) -> tuple[MotsSequence, float]:
    """Track all frames; returns the result sequence and the seconds spent in ``Tracker.update``
    (by ``clock``: ``wall`` time, or this process's ``cpu`` time, which other processes on a
    shared machine do not inflate)."""
    tracker = Tracker(config)
    objects = []
    spent = 0.0
    now = CLOCKS[clock]
    for t, frame in enumerate(frames):
        dets = frame.decode(height, width)  # decoding is the detector's cost, not the tracker's
        start = now()
        tracked = tracker.update(dets)
        spent += now() - start
        objects += tracked_to_mots(t, tracked, height, width)
    return MotsSequence.from_objects(name, objects), spent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="KITTI MOTS root with instances_txt/ and seqmaps/")
    parser.add_argument("--sequences", nargs="+", default=None, help=f"val sequences (default {' '.join(DEFAULT_SEQUENCES)})")
    parser.add_argument("--full", action="store_true", help="all sequences of the val seqmap")
    parser.add_argument("--noise", nargs="+", type=float, default=[0.0, 0.5, 1.0], help="noise levels (multipliers of the base rates)")
    parser.add_argument("--drop", type=float, default=0.1, help="base probability of dropping a detection")
    parser.add_argument("--morph", type=float, default=0.5, help="base probability of eroding/dilating a mask")
    parser.add_argument("--embedding", type=float, default=0.7, help="base scale of the vector noise (codes have norm ~1)")
    parser.add_argument("--fp", type=float, default=1.0, help="base mean number of false positives per frame")
    parser.add_argument("--options", nargs="+", default=None, help=f"tracker options (default all: {' '.join(_options())})")
    parser.add_argument("--iou-rule", default="trackeval", choices=["trackeval", "mots_tools"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print the JSON report only")
    parser.add_argument("--clock", choices=sorted(CLOCKS), default="wall",
                        help="what tracker_fps divides by: wall time in Tracker.update (default) or the process's CPU "
                             "time there (steadier when other processes load the machine)")
    parser.add_argument("--out", type=Path, default=None,
                        help="also write the tracks as OUT/<option>/noise<level>/<seq>.txt (a new folder: refused if it exists)")
    args = parser.parse_args(argv)

    try:
        from segtrack.metrics import evaluate
    except ImportError as err:
        print(f"oracle_tracking: error: segtrack.metrics.evaluate is not available ({err})", file=sys.stderr)
        return 2

    seqmap_path = args.data / "seqmaps" / "val.seqmap"
    entries = {e.name: e for e in read_seqmap(seqmap_path)}
    names = list(entries) if args.full else list(args.sequences or DEFAULT_SEQUENCES)
    unknown = [n for n in names if n not in entries]
    if unknown:
        parser.error(f"--sequences {' '.join(unknown)}: not in {seqmap_path} (val: {' '.join(entries)})")
    all_options = _options()
    option_names = args.options or list(all_options)
    bad = [o for o in option_names if o not in all_options]
    if bad:
        parser.error(f"--options {' '.join(bad)}: unknown; expected some of {' '.join(all_options)}")
    base = Noise(args.drop, args.morph, args.embedding, args.fp)
    if args.out is not None and args.out.exists():
        parser.error(f"--out {args.out}: already exists; name a new folder")

    gt = {n: read_mots_txt(args.data / "instances_txt" / f"{n}.txt", name=n) for n in names}
    lengths = {n: entries[n].last_frame + 1 for n in names}
    default_config = TrackerConfig()
    report: dict = {"noise": args.noise, "clock": args.clock, "options": {o: {} for o in option_names}}
    for level in args.noise:
        noise = base.scaled(level)
        detections = {
            n: make_oracle_detections(gt[n], lengths[n], noise, seed=args.seed * 100003 + i * 1009 + int(level * 1000))
            for i, n in enumerate(names)
        }
        for option in option_names:
            config = all_options[option](default_config)
            config.validate()
            results, spent, frames = {}, 0.0, 0
            for n in names:
                height, width = gt[n].image_size
                results[n], seconds = run_tracker(config, n, detections[n], height, width, args.clock)
                spent += seconds
                frames += lengths[n]
            scores = evaluate(gt, results, lengths, iou_rule=args.iou_rule)
            if args.out is not None:
                folder = args.out / option / f"noise{level:g}"
                folder.mkdir(parents=True)
                for n, seq in results.items():
                    write_mots_txt(folder / f"{n}.txt", seq)
            row = {
                "sMOTSA_car": scores["car"]["sMOTSA"],
                "sMOTSA_pedestrian": scores["pedestrian"]["sMOTSA"],
                "IDS_car": scores["car"]["IDS"],
                "IDS_pedestrian": scores["pedestrian"]["IDS"],
                "tracker_fps": frames / spent if spent > 0 else float("inf"),
            }
            report["options"][option][str(level)] = row
            if not args.json:
                # Wall-clock fps depends on the machine's load; the ratio to the default option,
                # measured in the same run on the same detections, is the comparable number.
                base_row = report["options"].get("default", {}).get(str(level))
                ratio = f"  x{row['tracker_fps'] / base_row['tracker_fps']:.2f} default" if base_row else ""
                print(
                    f"noise {level:<4} {option:<9} sMOTSA car {row['sMOTSA_car']:6.2f} ped {row['sMOTSA_pedestrian']:6.2f}  "
                    f"IDS car {row['IDS_car']!s:>4} ped {row['IDS_pedestrian']!s:>4}  tracker {row['tracker_fps']:7.1f} fps{ratio}",
                    flush=True,
                )
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f"sequences {' '.join(names)}; base noise {dataclasses.asdict(base)}; {EMBEDDING_DIM}-d vectors")
    return 0


if __name__ == "__main__":
    sys.exit(main())
