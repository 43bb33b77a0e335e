"""Stage 2b: split a region that holds several objects by how its pixels move.

Two objects whose regions touch (a car behind another, two cars passing, the look-alike pair
that crosses) are one connected region, hence one target with a mask that matches neither (the
limit "Combining Multiple Tracking Modalities for Vehicle Tracking in Traffic Intersections"
names). On a fixed camera the objects of one region rarely move alike: each frame, dense
optical flow against the previous frame (OpenCV's DIS flow, at the size the background is
modelled; the ultrafast preset refined down to ``flow_scale``, half the size by default, about
2 ms for 256x128 on one core) gives every foreground pixel a motion vector, and
:func:`split_by_motion` cuts a region in two when its vectors fall into two groups:

1. 2-means on the region's vectors, started from the extremes along their main axis
   (:mod:`~segtrack.classic.grouping`, shared with the colour split);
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
from segtrack.classic.grouping import parts_of_groups, sample_two_means, split_recursively
from segtrack.data import PEDESTRIAN


#: A window that holds any frame.
WHOLE = (0, 1 << 30, 0, 1 << 30)

#: Model pixels of context around the regions that the flow is computed for.
FLOW_MARGIN = 32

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


def _split_once(mask: np.ndarray, offset: tuple[int, int], flow: np.ndarray, cfg: SplitConfig, scale: float) -> list[np.ndarray]:
    """``mask`` (a crop whose top-left pixel is ``offset`` = ``(x, y)`` in the source frame) cut in
    its two motion groups' parts (crops alike), or ``[]`` when its pixels move alike."""
    ys, xs = np.nonzero(mask)
    if ys.size < 2 * cfg.min_area:
        return []
    fy = np.minimum(((ys + offset[1]) * scale).astype(np.int64), flow.shape[0] - 1)
    fx = np.minimum(((xs + offset[0]) * scale).astype(np.int64), flow.shape[1] - 1)
    vectors = flow[fy, fx].astype(np.float64) / scale
    # 2-means on a sample (a car at 768x432 has ~10,000 vectors), then every pixel to the nearer centre.
    labels, centres, apart = sample_two_means(vectors)
    share = float(labels.mean())
    if min(share, 1 - share) < cfg.min_share or np.linalg.norm(centres[1] - centres[0]) < cfg.min_speed_difference:
        return []
    if apart < cfg.min_separation:
        return []
    label_crop = np.zeros(mask.shape, bool)
    label_crop[ys, xs] = labels
    return parts_of_groups(mask, [~label_crop, label_crop], cfg.min_area)


def split_mask(mask: np.ndarray, flow: np.ndarray, cfg: SplitConfig, scale: float) -> list[np.ndarray]:
    """``mask`` (``bool [H, W]``, source size) cut by the motion of its pixels: at most ``max_parts``
    disjoint masks covering it, ``[mask]`` when it stays whole.

    ``flow`` is ``float32 [h, w, 2]`` at the model size, ``scale`` = model / source size.
    """
    return split_recursively(mask, lambda crop, offset: _split_once(crop, offset, flow, cfg, scale), cfg.max_parts)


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
