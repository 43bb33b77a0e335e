"""Counts of MOTS annotations: frames, masks, tracks and mask/box pixel totals per class.

``total`` covers every annotated object, ignore regions included (so its ``tracks`` counts the
ignore id ``10000`` of a sequence as one). ``ratio`` is ``mask_pixels / box_pixels`` (how much of
its tight box a mask fills), ``None`` when there is no box. Track counts of ``all`` are sums over
sequences, since ids are per sequence. Pixel counts come from the RLE directly (no decoding).
"""

from __future__ import annotations

from typing import TypedDict

import numpy as np
from pycocotools import mask as mask_utils

from segtrack.data.coco_rle import rle_areas
from segtrack.data.dataset_index import MotsDatasetIndex
from segtrack.data.mots_objects import CAR, PEDESTRIAN, MotsSequence

STAT_CLASSES: dict[str, int | None] = {"car": CAR, "pedestrian": PEDESTRIAN, "total": None}
_COUNTS = ("masks", "tracks", "mask_pixels", "box_pixels")


class ClassStats(TypedDict):
    masks: int
    tracks: int
    mask_pixels: int
    box_pixels: int
    ratio: float | None


class SequenceStats(TypedDict):
    """One sequence (or all of them): the keys are ``"frames"`` and those of :data:`STAT_CLASSES`."""

    frames: int
    car: ClassStats
    pedestrian: ClassStats
    total: ClassStats


class DatasetStats(TypedDict):
    sequences: dict[str, SequenceStats]
    all: SequenceStats


def _class_stats(masks: int, tracks: int, mask_pixels: int, box_pixels: int) -> ClassStats:
    return {
        "masks": masks,
        "tracks": tracks,
        "mask_pixels": mask_pixels,
        "box_pixels": box_pixels,
        "ratio": (mask_pixels / box_pixels) if box_pixels else None,
    }


def sequence_stats(seq: MotsSequence, num_frames: int) -> SequenceStats:
    """``{"frames", "car": {...}, "pedestrian": {...}, "total": {...}}`` for one sequence."""
    objects = list(seq.objects())
    rles = [o.rle_dict for o in objects]
    areas = rle_areas(rles)
    boxes = mask_utils.toBbox(rles) if rles else np.zeros((0, 4))
    box_areas = np.rint(boxes[:, 2] * boxes[:, 3]).astype(np.int64)
    classes = np.fromiter((o.class_id for o in objects), dtype=np.int64, count=len(objects))

    def of_class(class_id: int | None) -> ClassStats:
        sel = np.ones(len(objects), bool) if class_id is None else classes == class_id
        tracks = len({o.obj_id for o, s in zip(objects, sel) if s})
        return _class_stats(int(sel.sum()), tracks, int(areas[sel].sum()), int(box_areas[sel].sum()))

    return {"frames": num_frames, "car": of_class(CAR), "pedestrian": of_class(PEDESTRIAN), "total": of_class(None)}


def dataset_stats(index: MotsDatasetIndex) -> DatasetStats:
    """Stats of every sequence of ``index`` and their sum: ``{"sequences": {...}, "all": {...}}``."""
    sequences = {name: sequence_stats(index.annotations(name), index.num_frames(name)) for name in index.sequences}

    def summed(key: str) -> ClassStats:
        return _class_stats(**{f: sum(s[key][f] for s in sequences.values()) for f in _COUNTS})

    overall: SequenceStats = {
        "frames": sum(s["frames"] for s in sequences.values()),
        "car": summed("car"),
        "pedestrian": summed("pedestrian"),
        "total": summed("total"),
    }
    return {"sequences": sequences, "all": overall}


def format_stats_table(stats: DatasetStats) -> str:
    """A fixed-width table: one row per sequence, then ``all``."""
    header1 = f"{'':>8} {'':>6} |"
    header2 = f"{'sequence':>8} {'frames':>6} |"
    for key in STAT_CLASSES:
        header1 += f" {key:^46} |"
        header2 += f" {'masks':>6} {'tracks':>6} {'mask_px':>11} {'box_px':>11} {'ratio':>6} |"
    rows = [header1, header2, "-" * len(header2)]

    def row(name: str, s: SequenceStats) -> str:
        text = f"{name:>8} {s['frames']:>6} |"
        for key in STAT_CLASSES:
            c = s[key]
            ratio = "-" if c["ratio"] is None else f"{c['ratio']:.3f}"
            text += f" {c['masks']:>6} {c['tracks']:>6} {c['mask_pixels']:>11} {c['box_pixels']:>11} {ratio:>6} |"
        return text

    for name, s in stats["sequences"].items():
        rows.append(row(name, s))
    rows.append("-" * len(header2))
    rows.append(row("all", stats["all"]))
    return "\n".join(rows)
