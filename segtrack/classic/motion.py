"""Stage 2b: split a region that holds several objects by how its pixels move.

Two objects whose regions touch (a car behind another, two cars passing, the look-alike pair
that crosses) are one connected region, hence one target with a mask that matches neither (the
limit "Combining Multiple Tracking Modalities for Vehicle Tracking in Traffic Intersections"
names). On a fixed camera the objects of one region rarely move alike: each frame, dense
optical flow against the previous frame (OpenCV's DIS flow, at the size the background is
modelled; the ultrafast preset refined down to ``flow_scale``, half the size by default, about
2 ms for 256x128 on one core) gives every foreground pixel a motion vector, and
:func:`split_by_motion` cuts a region in two when its vectors fall into two groups:

1. 2-means on the region's vectors, started from the extremes along their main axis;
2. the split is kept when each group holds at least ``min_share`` of the region and the two
   centres lie ``min_separation`` pooled within-group deviations apart (a single object's flow
   varies too, blurred into the background at its rim: 2-means cuts any one spread of vectors
   at about 2.7 deviations) and at least ``min_speed_difference`` pixels per frame (source size);
3. each group's pixels are opened (3x3) and its largest connected component, when it has at
   least ``min_area`` source pixels, becomes a part; the region's other pixels go to the nearest
   part;
4. each part is tried again, up to ``max_parts`` parts per region.

A region whose objects move alike (or stand) is left whole. The parts are :class:`Blob` s like
the regions of :func:`segtrack.classic.blobs.extract_blobs`, so the classifier and the tracker
take them unchanged.
"""

from __future__ import annotations

import cv2
import numpy as np

from segtrack.classic.blobs import Blob, blob_from_mask
from segtrack.classic.config import SplitConfig
from segtrack.data import PEDESTRIAN


#: A window that holds any frame.
WHOLE = (0, 1 << 30, 0, 1 << 30)

#: Model pixels of context around the regions that the flow is computed for.
FLOW_MARGIN = 32

#: At most this many motion vectors of a region go into its 2-means.
MAX_VECTORS = 2000


class MotionField:
    """Dense flow of consecutive frames at one size (``uint8`` grey ``[h, w]`` in, ``float32 [h, w, 2]`` out)."""

    def __init__(self, finest_scale: int = 1) -> None:
        self._flow = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST)
        # The presets stop at a quarter of the size: too coarse for a car 20 pixels wide.
        self._flow.setFinestScale(finest_scale)
        self._previous: np.ndarray | None = None

    def next(self, grey: np.ndarray, window: tuple[int, int, int, int] | None = WHOLE) -> np.ndarray | None:
        """Flow from the previous frame to ``grey`` (pixels per frame, ``float32 [h, w, 2]``), computed
        inside ``window`` ``(y0, y1, x0, x1)`` only (zero elsewhere); ``None`` for the first frame or
        when ``window`` is ``None`` (the frame is still kept for the next call)."""
        grey = np.ascontiguousarray(grey)
        previous, self._previous = self._previous, grey
        if window is None or previous is None or previous.shape != grey.shape:
            return None
        h, w = grey.shape
        y0, y1, x0, x1 = max(0, window[0]), min(h, window[1]), max(0, window[2]), min(w, window[3])
        flow = np.zeros((h, w, 2), np.float32)
        if y1 - y0 >= 16 and x1 - x0 >= 16:
            flow[y0:y1, x0:x1] = self._flow.calc(np.ascontiguousarray(previous[y0:y1, x0:x1]),
                                                 np.ascontiguousarray(grey[y0:y1, x0:x1]), None)
        return flow

    def reset(self) -> None:
        self._previous = None


def two_means(vectors: np.ndarray, iterations: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """2-means of ``vectors [N, 2]``: ``(labels bool [N], centres [2, 2])`` (label True = centre 1).

    Started from the two extreme vectors along the main axis of their spread, so the result is
    deterministic.
    """
    mean = vectors.mean(axis=0)
    centred = vectors - mean
    cov = centred.T @ centred / max(len(vectors), 1)
    axis = np.linalg.eigh(cov)[1][:, -1]
    along = centred @ axis
    centres = np.stack([vectors[int(np.argmin(along))], vectors[int(np.argmax(along))]]).astype(np.float64)
    labels = np.zeros(len(vectors), bool)
    for _ in range(iterations):
        d0 = ((vectors - centres[0]) ** 2).sum(axis=1)
        d1 = ((vectors - centres[1]) ** 2).sum(axis=1)
        new = d1 < d0
        if new.all() or not new.any():
            break
        centres = np.stack([vectors[~new].mean(axis=0), vectors[new].mean(axis=0)])
        if np.array_equal(new, labels):
            break
        labels = new
    return labels, centres


def separation(vectors: np.ndarray, labels: np.ndarray, centres: np.ndarray) -> float:
    """How far apart the two groups' centres are: their distance over the pooled within-group
    std along the line through them (2-means cuts one spread of vectors at about 2.7; two
    objects moving apart give more)."""
    gap = centres[1] - centres[0]
    distance = float(np.linalg.norm(gap))
    if distance == 0.0:
        return 0.0
    along = vectors @ (gap / distance)
    pooled = (np.var(along[labels]) * labels.sum() + np.var(along[~labels]) * (~labels).sum()) / len(along)
    return distance / max(float(np.sqrt(pooled)), 1e-6)


def _parts(crop: np.ndarray, labels: np.ndarray, min_area: int) -> list[np.ndarray]:
    """The largest component (``bool`` crop) of each label of ``labels`` inside ``crop``, other pixels
    joining the nearest; ``[]`` unless both labels have one of at least ``min_area`` pixels."""
    kernel = np.ones((3, 3), np.uint8)
    parts: list[np.ndarray] = []
    for value in (False, True):
        group = (crop & (labels == value)).astype(np.uint8)
        group = cv2.morphologyEx(group, cv2.MORPH_OPEN, kernel)
        count, comp, stats, _ = cv2.connectedComponentsWithStats(group, connectivity=8)
        if count > 1:
            # The group's largest piece is the part; slivers along the motion boundary are not.
            k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
            if stats[k, cv2.CC_STAT_AREA] >= min_area:
                parts.append(comp == k)
    if len(parts) < 2:
        return []
    taken = np.logical_or.reduce(parts)
    rest = crop & ~taken
    if rest.any():
        # Distance of every pixel to each part: a leftover pixel joins the nearest.
        dist = np.stack([cv2.distanceTransform((~p).astype(np.uint8), cv2.DIST_L2, 3) for p in parts])
        nearest = np.argmin(dist, axis=0)
        parts = [p | (rest & (nearest == k)) for k, p in enumerate(parts)]
    return parts


def _split_once(mask: np.ndarray, offset: tuple[int, int], flow: np.ndarray, cfg: SplitConfig, scale: float) -> list[np.ndarray]:
    """``mask`` (a crop whose top-left pixel is ``offset`` = ``(x, y)`` in the source frame) cut in
    its two motion groups' parts (crops alike), or ``[]`` when its pixels move alike."""
    ys, xs = np.nonzero(mask)
    if ys.size < 2 * cfg.min_area:
        return []
    fy = np.minimum(((ys + offset[1]) * scale).astype(np.int64), flow.shape[0] - 1)
    fx = np.minimum(((xs + offset[0]) * scale).astype(np.int64), flow.shape[1] - 1)
    vectors = flow[fy, fx].astype(np.float64) / scale
    # 2-means on at most MAX_VECTORS of them (a car at 768x432 has ~10,000), then every pixel
    # to the nearer centre.
    sample = vectors[:: max(1, -(-len(vectors) // MAX_VECTORS))]
    sample_labels, centres = two_means(sample)
    labels = ((vectors - centres[1]) ** 2).sum(axis=1) < ((vectors - centres[0]) ** 2).sum(axis=1)
    share = float(labels.mean())
    if min(share, 1 - share) < cfg.min_share or np.linalg.norm(centres[1] - centres[0]) < cfg.min_speed_difference:
        return []
    if separation(sample, sample_labels, centres) < cfg.min_separation:
        return []
    label_crop = np.zeros(mask.shape, bool)
    label_crop[ys, xs] = labels
    return _parts(mask, label_crop, cfg.min_area)


def split_mask(mask: np.ndarray, flow: np.ndarray, cfg: SplitConfig, scale: float) -> list[np.ndarray]:
    """``mask`` (``bool [H, W]``, source size) cut by the motion of its pixels: at most ``max_parts``
    disjoint masks covering it, ``[mask]`` when it stays whole.

    ``flow`` is ``float32 [h, w, 2]`` at the model size, ``scale`` = model / source size.
    """
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return [mask]
    y0, y1, x0, x1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    done: list[np.ndarray] = []
    todo = [mask[y0:y1, x0:x1]]
    while todo:
        part = todo.pop(0)
        pieces = _split_once(part, (x0, y0), flow, cfg, scale) if len(done) + len(todo) + 2 <= cfg.max_parts else []
        if pieces and len(done) + len(todo) + len(pieces) <= cfg.max_parts:
            todo = pieces + todo
        else:
            done.append(part)
    if len(done) == 1:
        return [mask]
    out = []
    for piece in done:
        full = np.zeros_like(mask)
        full[y0:y1, x0:x1] = piece
        out.append(full)
    return out


def split_by_motion(blobs: list[Blob], flow: np.ndarray | None, cfg: SplitConfig, scale: float) -> list[Blob]:
    """``blobs`` with every region whose pixels move in two ways replaced by its parts (order kept)."""
    if flow is None or not cfg.enabled:
        return blobs
    return split_regions(blobs, flow, cfg, scale)


def tried(blob: Blob, cfg: SplitConfig) -> bool:
    """Whether the split looks at ``blob``: large enough, and (with ``keep_pedestrians``) not already
    classified a pedestrian (one walking person's legs and body move two ways)."""
    return blob.area >= cfg.min_region_area and not (cfg.keep_pedestrians and blob.class_id == PEDESTRIAN)


def needs_flow(blobs: list[Blob], cfg: SplitConfig) -> bool:
    """Whether any region is large enough to be tried (the flow is computed only then)."""
    return cfg.enabled and any(tried(b, cfg) for b in blobs)


def flow_window(blobs: list[Blob], cfg: SplitConfig, scale: float) -> tuple[int, int, int, int] | None:
    """``(y0, y1, x0, x1)`` at the model size around every region large enough to be tried (plus
    :data:`FLOW_MARGIN`), or ``None`` when there is none: the flow is computed there only."""
    boxes = [b.box for b in blobs if tried(b, cfg)] if cfg.enabled else []
    if not boxes:
        return None
    union = np.stack(boxes)
    x0, y0 = union[:, 0].min() * scale, union[:, 1].min() * scale
    x1, y1 = union[:, 2].max() * scale, union[:, 3].max() * scale
    return (int(y0) - FLOW_MARGIN, int(np.ceil(y1)) + FLOW_MARGIN, int(x0) - FLOW_MARGIN, int(np.ceil(x1)) + FLOW_MARGIN)


def split_regions(blobs: list[Blob], flow: np.ndarray, cfg: SplitConfig, scale: float) -> list[Blob]:
    """:func:`split_by_motion` with a flow at hand."""
    out: list[Blob] = []
    for blob in blobs:
        if not tried(blob, cfg):
            out.append(blob)
            continue
        pieces = split_mask(blob.mask, flow, cfg, scale)
        if len(pieces) == 1:
            out.append(blob)
        else:
            out += [blob_from_mask(p) for p in pieces]
    return out
