"""Tracker output: disjoint masks per frame and conversion to KITTI MOTS objects (from mask crops)."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from segtrack.data.mots_objects import IGNORE_ID, MotsObject
from segtrack.tracking.masks import MaskCrop, encode_crop, first_overlap, overlapping_pairs


class TrackedObject:
    """One confirmed track's object in the current frame.

    ``mask`` is ``bool [H, W]`` (disjoint from the other objects of the frame), built on access
    from :attr:`crop` (a :class:`MaskCrop`), which writers and renderers use directly; ``box`` is
    ``float32 [4]`` x1y1x2y2 of the matched detection, ``score`` its detection score. The
    constructor takes the mask as either a frame array or a ``MaskCrop``.
    """

    def __init__(self, track_id: int, class_id: int, score: float, mask: np.ndarray | MaskCrop, box: np.ndarray) -> None:
        self.track_id = track_id
        self.class_id = class_id
        self.score = score
        self.crop = mask if isinstance(mask, MaskCrop) else MaskCrop.from_full(mask)
        self.box = box

    @property
    def mask(self) -> np.ndarray:
        return self.crop.full()

    @mask.setter
    def mask(self, value: np.ndarray | MaskCrop) -> None:
        self.crop = value if isinstance(value, MaskCrop) else MaskCrop.from_full(value)

    def __repr__(self) -> str:
        return f"TrackedObject(track_id={self.track_id}, class_id={self.class_id}, score={self.score:.3f}, mask={self.crop!r})"


def object_crop(obj: object) -> MaskCrop:
    """The mask of a tracked object as a crop: its ``crop`` when it has one (a
    :class:`TrackedObject`), else its ``mask`` frame array."""
    crop = getattr(obj, "crop", None)
    if isinstance(crop, MaskCrop):
        return crop
    return MaskCrop.from_full(np.asarray(getattr(obj, "mask"), dtype=bool))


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


def make_disjoint_crops(masks: Sequence[MaskCrop], scores: np.ndarray) -> list[MaskCrop]:
    """:func:`make_disjoint` on crops: the same pixels, at the cost of the overlaps.

    Returns new masks where a mask lost pixels and the given ones elsewhere (crops are never
    changed in place). A pixel claimed by several masks goes to the first of them in the
    stable order of decreasing ``scores``.
    """
    scores = np.asarray(scores)
    n = len(masks)
    if scores.shape != (n,):
        raise ValueError(f"make_disjoint_crops: expected {n} scores, got shape {scores.shape}")
    out = list(masks)
    if n < 2:
        return out
    pairs = [p for p in overlapping_pairs(masks, masks) if p[0] != p[1]]
    if not pairs:
        return out
    rank = np.empty(n, np.int64)
    rank[np.argsort(-scores, kind="stable")] = np.arange(n)
    ranks = rank.tolist()
    owned: dict[int, np.ndarray] = {}
    for i, j, x1, y1, x2, y2 in pairs:
        if ranks[j] >= ranks[i]:
            continue  # j comes after i: i keeps the pixels they share
        lost = masks[i].region(x1, y1, x2, y2) & masks[j].region(x1, y1, x2, y2)
        if not lost.any():
            continue
        if i not in owned:
            owned[i] = masks[i].crop.copy()
        c = owned[i]
        c[y1 - masks[i].y : y2 - masks[i].y, x1 - masks[i].x : x2 - masks[i].x] &= ~lost
    for i, crop in owned.items():
        out[i] = masks[i].with_crop(crop)
    return out


def tracked_to_mots(frame: int, objects: Sequence[TrackedObject], height: int, width: int) -> list[MotsObject]:
    """``MotsObject`` lines for one 0-based ``frame`` (id column = track id, class from the track).

    Objects with a ``crop`` (:class:`TrackedObject`) are encoded from it without a frame array;
    others from their ``mask``. Raises ``ValueError`` on a mask of another size, overlapping
    masks, a duplicate id or the reserved id 10000 — the evaluators reject all of these.
    """
    if frame < 0:
        raise ValueError(f"tracked_to_mots: frame must be >= 0 (0-based), got {frame}")
    seen: set[int] = set()
    masks: list[MaskCrop] = []
    for obj in objects:
        mask = object_crop(obj)
        if mask.size != (height, width):
            raise ValueError(f"tracked_to_mots: frame {frame}, track {obj.track_id}: mask shape {mask.size}, expected {(height, width)}")
        if obj.track_id in seen:
            raise ValueError(f"tracked_to_mots: frame {frame}: track id {obj.track_id} appears twice")
        if obj.track_id <= 0 or obj.track_id == IGNORE_ID:
            raise ValueError(f"tracked_to_mots: frame {frame}: track id {obj.track_id} is not a valid result id (positive, not {IGNORE_ID})")
        seen.add(obj.track_id)
        masks.append(mask)
    clash = first_overlap(masks)
    if clash is not None:
        raise ValueError(
            f"tracked_to_mots: frame {frame}: mask of track {objects[clash].track_id} overlaps an earlier mask; masks must be disjoint"
        )
    return [
        MotsObject(frame, int(obj.track_id), int(obj.class_id), height, width, encode_crop(mask)) for obj, mask in zip(objects, masks)
    ]
