"""Binary masks kept as box crops: a boolean crop, its offset in the frame and the frame's size.

A KITTI frame is 375 x 1242 = 466k pixels and a car a few thousand, so everything the tracker
does with masks (areas, mask IoU, the disjointness step, RLE encoding for the txt output) costs
the objects' size when done on crops and the frame's size when done on full-frame arrays.
:class:`MaskCrop` is that representation; ``MaskCrop.full()`` gives the ``bool [H, W]`` frame
array back for code that wants one.

RLE here is COCO's (pycocotools): run lengths over the frame in column-major order, starting
with a run of zeros, compressed into the ASCII counts string of the KITTI MOTS txt files.
:func:`encode_crop` and :func:`decode_rle` go between a crop and that string without building
the frame array, and give exactly pycocotools' strings and pixels.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from pycocotools import mask as mask_utils


class MaskCrop:
    """A binary mask of a ``height x width`` frame stored as ``crop`` (``bool [h, w]``), whose
    pixel ``crop[0, 0]`` is frame pixel ``(y, x)``.

    Every foreground pixel lies inside the crop, which need not be tight (:attr:`box` is the
    tight box). A crop is never modified in place once made: detections, tracks and outputs
    share them. An empty mask may have an empty crop.
    """

    __slots__ = ("crop", "x", "y", "height", "width", "_area", "_box")

    def __init__(self, crop: np.ndarray, x: int, y: int, height: int, width: int, *, tight: bool = False) -> None:
        crop = np.asarray(crop)
        if crop.dtype != bool:
            crop = crop.astype(bool)
        if crop.ndim != 2:
            raise ValueError(f"MaskCrop: crop must be [h, w], got shape {tuple(crop.shape)}")
        h, w = crop.shape
        x, y, height, width = int(x), int(y), int(height), int(width)
        if height <= 0 or width <= 0:
            raise ValueError(f"MaskCrop: frame size must be positive, got {height} x {width}")
        if x < 0 or y < 0 or x + w > width or y + h > height:
            raise ValueError(f"MaskCrop: crop {h} x {w} at (x={x}, y={y}) does not fit the {height} x {width} frame")
        self.crop = crop
        self.x, self.y, self.height, self.width = x, y, height, width
        self._area: int | None = None
        # ``tight``: the caller vouches that the crop is the mask's tight box (saves a pass).
        self._box: tuple[int, int, int, int] | None = (x, y, x + w, y + h) if tight and h and w else None

    def __getstate__(self) -> dict[str, object]:
        # Slots need explicit state for pickle protocols 0 and 1 (collectors are pickled).
        return {name: getattr(self, name) for name in self.__slots__}

    def __setstate__(self, state: dict[str, object]) -> None:
        for name, value in state.items():
            setattr(self, name, value)

    @classmethod
    def empty(cls, height: int, width: int) -> "MaskCrop":
        return cls(np.zeros((0, 0), bool), 0, 0, height, width)

    @classmethod
    def from_full(cls, mask: np.ndarray) -> "MaskCrop":
        """The tight crop (an own copy) of a full-frame ``[H, W]`` mask."""
        mask = np.asarray(mask)
        if mask.ndim != 2:
            raise ValueError(f"MaskCrop.from_full: expected a [H, W] mask, got shape {tuple(mask.shape)}")
        return crops_from_masks(mask[None])[0]

    @property
    def size(self) -> tuple[int, int]:
        """The frame size ``(height, width)``."""
        return self.height, self.width

    @property
    def area(self) -> int:
        """Number of foreground pixels."""
        if self._area is None:
            self._area = int(np.count_nonzero(self.crop))
        return self._area

    @property
    def box(self) -> tuple[int, int, int, int]:
        """Tight box ``(x1, y1, x2, y2)`` in frame pixels, ``x2``/``y2`` exclusive; ``(0, 0, 0, 0)``
        for an empty mask (the convention of :func:`segtrack.tracking.mask_boxes`)."""
        if self._box is None:
            rows = np.flatnonzero(self.crop.any(axis=1))
            if rows.size == 0:
                self._box = (0, 0, 0, 0)
            else:
                cols = np.flatnonzero(self.crop[rows[0] : rows[-1] + 1].any(axis=0))
                self._box = (self.x + int(cols[0]), self.y + int(rows[0]), self.x + int(cols[-1]) + 1, self.y + int(rows[-1]) + 1)
        return self._box

    def full(self) -> np.ndarray:
        """The mask as a new ``bool [H, W]`` frame array."""
        out = np.zeros((self.height, self.width), bool)
        h, w = self.crop.shape
        out[self.y : self.y + h, self.x : self.x + w] = self.crop
        return out

    def region(self, x1: int, y1: int, x2: int, y2: int) -> np.ndarray:
        """The mask over frame rectangle ``[y1, y2) x [x1, x2)``, which must lie inside the crop."""
        return self.crop[y1 - self.y : y2 - self.y, x1 - self.x : x2 - self.x]

    def with_crop(self, crop: np.ndarray) -> "MaskCrop":
        """A new mask with ``crop`` (same shape and place) in place of this one's."""
        return MaskCrop(crop, self.x, self.y, self.height, self.width)

    def __repr__(self) -> str:
        h, w = self.crop.shape
        return f"MaskCrop({h}x{w} at x={self.x}, y={self.y} of {self.height}x{self.width}, area={self.area})"


def crops_from_masks(masks: np.ndarray) -> list[MaskCrop]:
    """Tight crops (own copies) of full-frame masks ``[N, H, W]``."""
    masks = np.asarray(masks)
    if masks.dtype != bool:
        masks = masks.astype(bool)
    if masks.ndim != 3:
        raise ValueError(f"crops_from_masks: expected [N, H, W] masks, got shape {tuple(masks.shape)}")
    n, height, width = masks.shape
    if n == 0:
        return []
    rows_any = masks.any(axis=2)
    cols_any = masks.any(axis=1)
    out: list[MaskCrop] = []
    for i in range(n):
        rows = np.flatnonzero(rows_any[i])
        if rows.size == 0:
            out.append(MaskCrop.empty(height, width))
            continue
        cols = np.flatnonzero(cols_any[i])
        y1, y2, x1, x2 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
        out.append(MaskCrop(masks[i, y1:y2, x1:x2].copy(), x1, y1, height, width, tight=True))
    return out


def stack_masks(crops: Sequence[MaskCrop], height: int, width: int) -> np.ndarray:
    """``bool [N, H, W]`` frame arrays of ``crops``."""
    out = np.zeros((len(crops), height, width), bool)
    for i, c in enumerate(crops):
        h, w = c.crop.shape
        out[i, c.y : c.y + h, c.x : c.x + w] = c.crop
    return out


def crop_boxes(crops: Sequence[MaskCrop]) -> np.ndarray:
    """Tight boxes ``int64 [N, 4]`` of ``crops`` (see :attr:`MaskCrop.box`)."""
    return np.array([c.box for c in crops], dtype=np.int64).reshape(len(crops), 4)


def intersecting_pairs(boxes_a: np.ndarray, boxes_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pairs ``(i, j)`` (``int64 [P, 2]``) of ``[A, 4]`` and ``[B, 4]`` boxes (x2/y2 exclusive) that
    share at least one pixel, and the intersection rectangles ``int64 [P, 4]``."""
    x1 = np.maximum(boxes_a[:, None, 0], boxes_b[None, :, 0])
    y1 = np.maximum(boxes_a[:, None, 1], boxes_b[None, :, 1])
    x2 = np.minimum(boxes_a[:, None, 2], boxes_b[None, :, 2])
    y2 = np.minimum(boxes_a[:, None, 3], boxes_b[None, :, 3])
    pairs = np.argwhere((x2 > x1) & (y2 > y1))
    i, j = pairs[:, 0], pairs[:, 1]
    rects = np.stack([x1[i, j], y1[i, j], x2[i, j], y2[i, j]], axis=1) if pairs.size else np.zeros((0, 4), np.int64)
    return pairs, rects


#: Up to this many box pairs a Python loop beats the dozen NumPy calls of :func:`intersecting_pairs`.
_PYTHON_PAIRS = 256


def overlapping_pairs(a: Sequence[MaskCrop], b: Sequence[MaskCrop]) -> list[tuple[int, int, int, int, int, int]]:
    """``(i, j, x1, y1, x2, y2)`` for every pair of masks ``a[i]``, ``b[j]`` whose tight boxes share
    a pixel, with the intersection rectangle, in row-major order of ``(i, j)``."""
    boxes_a = [m.box for m in a]
    boxes_b = [m.box for m in b]
    if len(boxes_a) * len(boxes_b) > _PYTHON_PAIRS:
        pairs, rects = intersecting_pairs(
            np.array(boxes_a, np.int64).reshape(-1, 4), np.array(boxes_b, np.int64).reshape(-1, 4)
        )
        return [(i, j, x1, y1, x2, y2) for (i, j), (x1, y1, x2, y2) in zip(pairs.tolist(), rects.tolist())]
    out = []
    for i, (ax1, ay1, ax2, ay2) in enumerate(boxes_a):
        for j, (bx1, by1, bx2, by2) in enumerate(boxes_b):
            x1, y1, x2, y2 = max(ax1, bx1), max(ay1, by1), min(ax2, bx2), min(ay2, by2)
            if x2 > x1 and y2 > y1:
                out.append((i, j, x1, y1, x2, y2))
    return out


def first_overlap(crops: Sequence[MaskCrop]) -> int | None:
    """Index of the first mask that shares a pixel with an earlier one, or ``None`` if they are disjoint."""
    if len(crops) < 2:
        return None
    hits = []
    for i, j, x1, y1, x2, y2 in overlapping_pairs(crops, crops):
        if j < i and (crops[i].region(x1, y1, x2, y2) & crops[j].region(x1, y1, x2, y2)).any():
            hits.append(i)
    return min(hits) if hits else None


def rle_counts(mask: MaskCrop) -> np.ndarray:
    """COCO's uncompressed run lengths (``int64``, column-major over the frame, a run of zeros
    first) of ``mask``, computed from the crop alone."""
    height, width = mask.height, mask.width
    h, w = mask.crop.shape
    if mask.area == 0:
        return np.array([height * width], np.int64)
    # Column-major order of the crop, with a zero after every column when the crop is shorter
    # than the frame: runs of ones then never join across columns, as in the frame.
    stride = h + 1 if h < height else h
    flat = np.zeros((w, stride), np.int8)
    flat[:, :h] = mask.crop.T
    steps = np.diff(flat.ravel(), prepend=0, append=0)
    starts = np.flatnonzero(steps > 0)
    ends = np.flatnonzero(steps < 0)
    bounds = np.empty(starts.size * 2, np.int64)
    bounds[0::2] = starts
    bounds[1::2] = ends
    cols, rows = np.divmod(bounds, stride)
    bounds = (mask.x + cols) * height + mask.y + rows
    counts = np.diff(bounds, prepend=0, append=height * width)
    # A mask reaching the frame's last pixel ends on ones: no closing run of zeros.
    return counts[:-1] if counts[-1] == 0 else counts


def encode_crop(mask: MaskCrop) -> str:
    """The COCO compressed RLE counts string of ``mask`` over its whole frame (the string
    ``segtrack.data.encode_mask(mask.full())`` gives, without building the frame)."""
    counts = rle_counts(mask)
    rle = mask_utils.frPyObjects({"counts": counts.tolist(), "size": [mask.height, mask.width]}, mask.height, mask.width)
    return rle["counts"].decode("ascii")


def _decode_counts_string(counts: bytes) -> np.ndarray:
    """COCO's compressed counts string -> run lengths ``int64`` (pycocotools' rleFrString, vectorised:
    5-bit groups with a continuation bit and a sign bit, each run from the third on stored as
    the difference to the run two before)."""
    chars = np.frombuffer(counts, np.uint8).astype(np.int64) - 48
    if chars.size == 0:
        return np.zeros(0, np.int64)
    if chars.min() < 0 or chars.max() > 63 or chars[-1] & 0x20:
        raise ValueError(f"not a COCO RLE counts string: {counts[:40]!r}")
    last = np.flatnonzero((chars & 0x20) == 0)
    first = np.concatenate(([0], last[:-1] + 1))
    groups = last - first + 1
    shift = 5 * (np.arange(chars.size) - np.repeat(first, groups))
    values = np.add.reduceat((chars & 0x1F) << shift, first)
    negative = (chars[last] & 0x10) != 0
    values[negative] |= -1 << (5 * groups[negative])
    runs = values.copy()
    runs[1::2] = np.cumsum(values[1::2])
    runs[2::2] = np.cumsum(values[2::2])
    return runs


def decode_rle(rle: dict | str | bytes, height: int | None = None, width: int | None = None) -> MaskCrop:
    """The tight :class:`MaskCrop` of a COCO RLE: a pycocotools dict (``size`` and compressed
    ``counts``) or a counts string with ``height`` and ``width``. Same pixels as
    ``pycocotools.mask.decode``; only the mask's columns are built."""
    if isinstance(rle, dict):
        height, width = (int(v) for v in rle["size"])
        counts = rle["counts"]
    else:
        counts = rle
        if height is None or width is None:
            raise ValueError("decode_rle: a counts string needs height and width")
    if isinstance(counts, list):
        runs = np.asarray(counts, np.int64)
    else:
        runs = _decode_counts_string(counts.encode("ascii") if isinstance(counts, str) else bytes(counts))
    total = height * width
    if runs.size and (runs.min() < 0 or runs.sum() != total):
        raise ValueError(f"decode_rle: run lengths sum to {int(runs.sum())}, expected {height} x {width} = {total}")
    bounds = np.cumsum(runs)
    n_ones = runs.size // 2
    starts, ends = bounds[0 : 2 * n_ones : 2], bounds[1 : 2 * n_ones : 2]
    keep = ends > starts
    starts, ends = starts[keep], ends[keep]
    if starts.size == 0:
        return MaskCrop.empty(height, width)
    col0, col1 = int(starts[0]) // height, int(ends[-1] - 1) // height
    spans = starts // height != (ends - 1) // height  # a run over a column end covers row 0 and H-1
    row0 = 0 if spans.any() else int((starts % height).min())
    row1 = height if spans.any() else int(((ends - 1) % height).max()) + 1
    # The mask's columns in column-major order: alternate zeros and ones between the run bounds.
    origin = col0 * height
    edges = np.empty(starts.size * 2 + 2, np.int64)
    edges[0], edges[-1] = origin, (col1 + 1) * height
    edges[1:-1:2] = starts
    edges[2:-1:2] = ends
    values = np.zeros(edges.size - 1, bool)
    values[1::2] = True
    columns = np.repeat(values, np.diff(edges)).reshape(col1 - col0 + 1, height)
    crop = np.ascontiguousarray(columns[:, row0:row1].T)
    mask = MaskCrop(crop, col0, row0, height, width, tight=True)
    mask._area = int((ends - starts).sum())
    return mask
