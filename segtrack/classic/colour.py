"""Stage 2c: split a region that holds objects of different colours standing side by side.

Objects that touch and move alike (a queue of cars, a car parked beside another, people walking
together) stay one region after the motion split (:mod:`~segtrack.classic.motion`). The seed
paper's answer is its colour cue (mean shift on a target's colour histogram), which helps only
for targets already seen apart. This stage looks at the region's own colours: each region of at
least ``min_region_area`` source pixels is cut in two when

1. its *coloured* pixels (CIELAB chroma ``sqrt(a^2 + b^2)`` of the 3x3-smoothed frame at least
   ``min_chroma``; glass, tyres, shadows and grey paint are left out of the vote) hold at least
   ``2 * min_area`` pixels;
2. 2-means on their (a, b) gives two groups, each at least ``min_share`` of them, whose centres
   lie ``min_colour_distance`` apart and ``min_separation`` pooled deviations apart
   (:func:`~segtrack.classic.grouping.separation`);
3. the groups stand *side by side*: the middle 80% of each group's columns overlap by at most
   ``max_column_overlap`` of the narrower one. A car's body and its windows, a person's shirt
   and trousers are stacked, not side by side, so they are never cut apart;
4. each group's largest connected piece has ``min_area`` source pixels; the region's other
   pixels (the uncoloured ones too) join the nearest part.

Parts are tried again, up to ``max_parts`` per region. Look-alike objects (same paint) are not
separated here; a region of one colour is left whole.
"""

from __future__ import annotations

import cv2
import numpy as np

from segtrack.classic.blobs import Blob, blob_from_mask
from segtrack.classic.config import ColourSplitConfig
from segtrack.classic.grouping import parts_of_groups, sample_two_means, split_recursively
from segtrack.data import PEDESTRIAN


def lab_planes(image: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    """CIELAB (L, a, b) of the 3x3-smoothed RGB ``image`` inside ``box`` ``(x0, y0, x1, y1)``, OpenCV's
    8-bit scale with (a, b) centred on grey: ``float32 [y1 - y0, x1 - x0, 3]``."""
    x0, y0, x1, y1 = box
    h, w = image.shape[:2]
    # One pixel of context so that the smoothing at the crop's rim sees the frame, not a border.
    px0, py0, px1, py1 = max(0, x0 - 1), max(0, y0 - 1), min(w, x1 + 1), min(h, y1 + 1)
    crop = cv2.blur(np.ascontiguousarray(image[py0:py1, px0:px1]), (3, 3))
    lab = cv2.cvtColor(crop, cv2.COLOR_RGB2Lab)[y0 - py0 : y0 - py0 + (y1 - y0), x0 - px0 : x0 - px0 + (x1 - x0)]
    return lab.astype(np.float32) - np.array([0.0, 128.0, 128.0], np.float32)


def _middle(values: np.ndarray) -> tuple[float, float]:
    lo, hi = np.percentile(values, [10.0, 90.0])
    return float(lo), float(hi)


def column_overlap(xs_a: np.ndarray, xs_b: np.ndarray) -> float:
    """Overlap of the middle 80% of two pixel groups' columns, as a share of the narrower range."""
    a0, a1 = _middle(xs_a)
    b0, b1 = _middle(xs_b)
    inter = max(0.0, min(a1, b1) - max(a0, b0))
    return inter / max(min(a1 - a0, b1 - b0), 1.0)


def _split_once(
    mask: np.ndarray, offset: tuple[int, int], image: np.ndarray, cfg: ColourSplitConfig, max_overlap: float
) -> list[np.ndarray]:
    """``mask`` (a crop whose top-left pixel is ``offset`` = ``(x, y)`` in the frame) cut in its two
    colour groups' parts (crops alike), or ``[]`` when it holds one colour or stacked ones."""
    h, w = mask.shape
    lab = lab_planes(image, (offset[0], offset[1], offset[0] + w, offset[1] + h))
    ys, xs = np.nonzero(mask)
    vectors = lab[ys, xs, 1:].astype(np.float64)
    coloured = np.hypot(vectors[:, 0], vectors[:, 1]) >= cfg.min_chroma
    if coloured.sum() < 2 * cfg.min_area:
        return []
    ys, xs, vectors = ys[coloured], xs[coloured], vectors[coloured]
    labels, centres, apart = sample_two_means(vectors)
    share = float(labels.mean())
    if min(share, 1 - share) < cfg.min_share or np.linalg.norm(centres[1] - centres[0]) < cfg.min_colour_distance:
        return []
    if apart < cfg.min_separation or column_overlap(xs[labels], xs[~labels]) > max_overlap:
        return []
    groups = [np.zeros(mask.shape, bool), np.zeros(mask.shape, bool)]
    groups[0][ys[~labels], xs[~labels]] = True
    groups[1][ys[labels], xs[labels]] = True
    return parts_of_groups(mask, groups, cfg.min_area)


def split_mask_by_colour(mask: np.ndarray, image: np.ndarray, cfg: ColourSplitConfig, max_overlap: float) -> list[np.ndarray]:
    """``mask`` (``bool [H, W]``) of RGB ``image`` (``uint8 [H, W, 3]``) cut by colour: at most
    ``max_parts`` disjoint masks covering it, ``[mask]`` when it stays whole. Two colour groups
    whose columns overlap more than ``max_overlap`` (a share of the narrower) stay together."""
    return split_recursively(mask, lambda crop, offset: _split_once(crop, offset, image, cfg, max_overlap), cfg.max_parts)


def split_by_colour(blobs: list[Blob], image: np.ndarray, cfg: ColourSplitConfig) -> list[Blob]:
    """``blobs`` with every large region of two side-by-side colours replaced by its parts (order kept)."""
    if not cfg.enabled:
        return blobs
    out: list[Blob] = []
    for blob in blobs:
        if blob.area < cfg.min_region_area:
            out.append(blob)
            continue
        overlap = cfg.max_column_overlap_pedestrian if blob.class_id == PEDESTRIAN else cfg.max_column_overlap_car
        pieces = split_mask_by_colour(blob.mask, image, cfg, overlap)
        out += [blob] if len(pieces) == 1 else [blob_from_mask(p) for p in pieces]
    return out
