"""Stage 4c: the mean-shift colour cue (Comaniciu, Ramesh and Meer, "Kernel-based object tracking").

A target's model is an RGB histogram (``bins`` per channel) of its region's pixels inside the
central half of its box (as in "Combining Multiple Tracking Modalities for Vehicle Tracking in
Traffic Intersections": the box corners are mostly background),
weighted against the ring of background around the box (that paper's Eq. 2,
``w_u = min(B* / B_u, 1)``), which lowers the colours the target shares with its surroundings.
Each frame, ``cv2.meanShift`` climbs the back-projection of that model from the predicted window;
its centre is a position measurement independent of the blob (it still works when two targets'
regions have merged into one). Its noise (that paper's Section 6): a Gaussian fitted, per axis,
to the Bhattacharyya similarity at the found centre and one box size either side.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

_RANGES = [0, 256, 0, 256, 0, 256]
_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 10, 1.0)


class MeanShiftResult(NamedTuple):
    center: np.ndarray  # [2] image point (pixel-edge coordinates, like box centres)
    std: np.ndarray  # [2] noise std per axis, pixels
    similarity: float  # Bhattacharyya coefficient at the centre, 0..1


def _clip_box(box: np.ndarray, height: int, width: int) -> tuple[int, int, int, int] | None:
    x1, y1 = max(0, int(np.floor(box[0]))), max(0, int(np.floor(box[1])))
    x2, y2 = min(width, int(np.ceil(box[2]))), min(height, int(np.ceil(box[3])))
    if x2 - x1 < 1 or y2 - y1 < 1:
        return None
    return x1, y1, x2, y2


def _histogram(image: np.ndarray, bins: int, mask: np.ndarray | None = None) -> np.ndarray:
    hist = cv2.calcHist([image], [0, 1, 2], mask, [bins] * 3, _RANGES)
    return hist


def target_model(image: np.ndarray, box: np.ndarray, mask: np.ndarray, bins: int) -> np.ndarray | None:
    """Background-weighted colour model ``float32 [bins, bins, bins]`` (sums to 1), or ``None`` when empty.

    ``image`` RGB ``uint8 [H, W, 3]``, ``box`` x1y1x2y2, ``mask`` the target's ``bool [H, W]`` region.
    """
    height, width = image.shape[:2]
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    bw, bh = box[2] - box[0], box[3] - box[1]
    inner = _clip_box(np.array([cx - bw / 4, cy - bh / 4, cx + bw / 4, cy + bh / 4]), height, width)
    if inner is None:
        return None
    x1, y1, x2, y2 = inner
    region = np.ascontiguousarray(mask[y1:y2, x1:x2]).astype(np.uint8)
    if not region.any():
        return None
    q = _histogram(np.ascontiguousarray(image[y1:y2, x1:x2]), bins, region)
    outer = _clip_box(np.array([box[0] - bw / 2, box[1] - bh / 2, box[2] + bw / 2, box[3] + bh / 2]), height, width)
    if outer is not None:
        ox1, oy1, ox2, oy2 = outer
        ring = np.ones((oy2 - oy1, ox2 - ox1), np.uint8)
        bx = _clip_box(box, height, width)
        if bx is not None:
            ring[bx[1] - oy1:bx[3] - oy1, bx[0] - ox1:bx[2] - ox1] = 0
        if ring.any():
            background = _histogram(np.ascontiguousarray(image[oy1:oy2, ox1:ox2]), bins, ring)
            present = background > 0
            if present.any():
                weights = np.ones_like(q)
                weights[present] = np.minimum(background[present].min() / background[present], 1.0)
                q = q * weights
    total = float(q.sum())
    if total <= 0:
        return None
    return (q / total).astype(np.float32)


def similarity(image: np.ndarray, box: np.ndarray, model: np.ndarray) -> float:
    """Bhattacharyya coefficient of ``model`` and the colour histogram inside ``box`` (0 when outside)."""
    height, width = image.shape[:2]
    clipped = _clip_box(box, height, width)
    if clipped is None:
        return 0.0
    x1, y1, x2, y2 = clipped
    p = _histogram(np.ascontiguousarray(image[y1:y2, x1:x2]), model.shape[0])
    p /= max(float(p.sum()), 1.0)
    return float(np.sqrt(p * model).sum())


def locate(image: np.ndarray, model: np.ndarray, box: np.ndarray, min_std: float) -> MeanShiftResult | None:
    """Mean shift from ``box`` (the predicted x1y1x2y2) within twice its size around it; ``None`` if lost."""
    height, width = image.shape[:2]
    bw, bh = float(box[2] - box[0]), float(box[3] - box[1])
    search = _clip_box(np.array([box[0] - bw, box[1] - bh, box[2] + bw, box[3] + bh]), height, width)
    start = _clip_box(box, height, width)
    if search is None or start is None or bw < 1 or bh < 1:
        return None
    sx1, sy1, sx2, sy2 = search
    roi = np.ascontiguousarray(image[sy1:sy2, sx1:sx2])
    scaled = model * (255.0 / max(float(model.max()), 1e-12))
    prob = cv2.calcBackProject([roi], [0, 1, 2], scaled, _RANGES, 1)
    x1, y1, x2, y2 = start
    window = (x1 - sx1, y1 - sy1, x2 - x1, y2 - y1)
    if not prob[window[1]:window[1] + window[3], window[0]:window[0] + window[2]].any():
        return None
    _, (wx, wy, ww, wh) = cv2.meanShift(prob, window, _CRITERIA)
    # A start window clipped at the frame edge keeps its offset from the predicted centre.
    offset_x = (box[0] + box[2]) / 2.0 - (x1 + x2) / 2.0
    offset_y = (box[1] + box[3]) / 2.0 - (y1 + y2) / 2.0
    cx = sx1 + wx + ww / 2.0 + offset_x
    cy = sy1 + wy + wh / 2.0 + offset_y
    found = np.array([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2])
    rho0 = similarity(image, found, model)
    if rho0 <= 0:
        return None
    std = np.empty(2)
    for axis, size in ((0, bw), (1, bh)):
        shift = np.zeros(4)
        shift[[axis, axis + 2]] = size
        rho_minus = similarity(image, found - shift, model)
        rho_plus = similarity(image, found + shift, model)
        # ln rho is a parabola for a Gaussian: the drop one box size away gives its width.
        drop = np.log(rho0) - 0.5 * (np.log(max(rho_minus, 1e-6)) + np.log(max(rho_plus, 1e-6)))
        std[axis] = size / np.sqrt(2.0 * drop) if drop > 1e-6 else size
    return MeanShiftResult(np.array([cx, cy]), np.maximum(std, min_std), rho0)
