"""Tracker output: disjoint masks per frame and conversion to KITTI MOTS objects."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from segtrack.data.coco_rle import encode_mask
from segtrack.data.mots_objects import IGNORE_ID, MotsObject


@dataclass
class TrackedObject:
    """One confirmed track's object in the current frame.

    ``mask`` is ``bool [H, W]`` (disjoint from the other objects of the frame), ``box`` is
    ``float32 [4]`` x1y1x2y2 of the matched detection, ``score`` its detection score.
    """

    track_id: int
    class_id: int
    score: float
    mask: np.ndarray
    box: np.ndarray


def make_disjoint(masks: np.ndarray, scores: np.ndarray) -> np.ndarray:
    """Give every pixel claimed by several masks to the highest-scoring one.

    ``masks`` is ``bool [N, H, W]``, ``scores`` ``[N]`` (any priority: the detection scores, or
    the boxes' bottom edges for the tracker's ``overlap_priority: nearest``); returns a new
    ``bool [N, H, W]`` whose masks do not overlap (a mask may become empty). Ties go to the lower
    index (stable sort).
    """
    masks = np.asarray(masks, dtype=bool)
    scores = np.asarray(scores)
    if masks.ndim != 3 or scores.shape != (masks.shape[0],):
        raise ValueError(f"make_disjoint: expected masks [N, H, W] and scores [N], got {masks.shape} and {scores.shape}")
    n = masks.shape[0]
    out = masks.copy()
    if n < 2:
        return out
    flat = out.reshape(n, -1)
    # Only contested pixels need a decision; on real frames they are a small fraction.
    contested = np.flatnonzero(flat.sum(axis=0, dtype=np.uint16) > 1)
    if contested.size == 0:
        return out
    order = np.argsort(-scores, kind="stable")
    priority = np.empty(n, np.int64)
    priority[order] = np.arange(n, 0, -1)  # first in score order gets the highest priority
    sub = flat[:, contested]
    winner = np.argmax(np.where(sub, priority[:, None], 0), axis=0)
    flat[:, contested] = sub & (np.arange(n)[:, None] == winner[None, :])
    return out


def tracked_to_mots(frame: int, objects: Sequence[TrackedObject], height: int, width: int) -> list[MotsObject]:
    """``MotsObject`` lines for one 0-based ``frame`` (id column = track id, class from the track).

    Raises ``ValueError`` on a mask of another size, overlapping masks, a duplicate id or the
    reserved id 10000 — the evaluators reject all of these.
    """
    if frame < 0:
        raise ValueError(f"tracked_to_mots: frame must be >= 0 (0-based), got {frame}")
    seen: set[int] = set()
    masks: list[np.ndarray] = []
    for obj in objects:
        mask = np.asarray(obj.mask, dtype=bool)
        if mask.shape != (height, width):
            raise ValueError(f"tracked_to_mots: frame {frame}, track {obj.track_id}: mask shape {mask.shape}, expected {(height, width)}")
        if obj.track_id in seen:
            raise ValueError(f"tracked_to_mots: frame {frame}: track id {obj.track_id} appears twice")
        if obj.track_id <= 0 or obj.track_id == IGNORE_ID:
            raise ValueError(f"tracked_to_mots: frame {frame}: track id {obj.track_id} is not a valid result id (positive, not {IGNORE_ID})")
        seen.add(obj.track_id)
        masks.append(mask)
    if len(masks) > 1:
        count = np.sum(masks, axis=0, dtype=np.uint16)
        if count.max() > 1:
            # Name the first object whose mask meets an earlier one.
            union = np.zeros((height, width), dtype=bool)
            for obj, mask in zip(objects, masks):
                if (union & mask).any():
                    raise ValueError(
                        f"tracked_to_mots: frame {frame}: mask of track {obj.track_id} overlaps an earlier mask; masks must be disjoint"
                    )
                union |= mask
    return [
        MotsObject(frame, int(obj.track_id), int(obj.class_id), height, width, encode_mask(mask)) for obj, mask in zip(objects, masks)
    ]
