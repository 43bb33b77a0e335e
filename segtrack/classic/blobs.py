"""Stage 2: foreground mask -> regions (masks at the source size, boxes, oriented boxes).

Opening removes speckle, closing fills holes inside an object (both at the model size, with
elliptical kernels), then 8-connected components become :class:`Blob` s. A region keeps its
pixel mask at the source resolution (nearest-neighbour upsampling of the label image when the
background ran at a reduced size) so the tracker can output it as the object's MOTS mask, its
pixel-edge box ``x1, y1, x2, y2`` and its oriented box from ``cv2.minAreaRect`` (tighter than
the axis-aligned box for turned vehicles; the classifier reads its sides and angle).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from segtrack.classic.config import BlobConfig


@dataclass
class Blob:
    """One foreground region at the source resolution.

    ``mask`` ``bool [H, W]``; ``box`` ``float32 [4]`` pixel-edge x1y1x2y2; ``center`` the mask's
    centroid ``(x, y)`` in pixel-centre coordinates plus 0.5 (so the box centre of a solid
    rectangle); ``rect`` ``((cx, cy), (w, h), angle)`` as ``cv2.minAreaRect`` gives it;
    ``class_id`` is set by :func:`segtrack.classic.classify.classify_blobs`.
    """

    mask: np.ndarray
    box: np.ndarray
    area: int
    center: np.ndarray
    rect: tuple[tuple[float, float], tuple[float, float], float]
    class_id: int = 0


def _kernel(size: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))


def clean_foreground(foreground: np.ndarray, cfg: BlobConfig) -> np.ndarray:
    """``uint8 {0, 1}`` mask after opening and closing."""
    fg = np.asarray(foreground, dtype=np.uint8)
    if cfg.open_size > 1:
        fg = cv2.morphologyEx(fg, cv2.MORPH_OPEN, _kernel(cfg.open_size))
    if cfg.close_size > 1:
        fg = cv2.morphologyEx(fg, cv2.MORPH_CLOSE, _kernel(cfg.close_size))
    return fg


def extract_blobs(foreground: np.ndarray, frame_size: tuple[int, int], cfg: BlobConfig) -> list[Blob]:
    """Regions of ``foreground`` (``bool [h, w]`` at the model size) as blobs at ``frame_size`` ``(H, W)``.

    Components are found at the model size; each region's crop alone is brought to the source
    size (nearest neighbour). Regions smaller than ``cfg.min_area`` source pixels are dropped.
    Blobs come in label order (row-major order of each region's first pixel): deterministic.
    """
    height, width = frame_size
    fg = clean_foreground(foreground, cfg)
    if not fg.any():
        return []
    fh, fw = fg.shape
    sx, sy = width / fw, height / fh
    count, labels, stats, _ = cv2.connectedComponentsWithStats(fg, connectivity=8)
    blobs: list[Blob] = []
    for k in range(1, count):
        x, y, w, h, area = (int(v) for v in stats[k])
        if area * sx * sy < cfg.min_area:
            continue
        crop = (labels[y:y + h, x:x + w] == k).astype(np.uint8)
        if (fh, fw) != (height, width):
            x0, y0 = int(round(x * sx)), int(round(y * sy))
            x1, y1 = min(width, int(round((x + w) * sx))), min(height, int(round((y + h) * sy)))
            crop = cv2.resize(crop, (x1 - x0, y1 - y0), interpolation=cv2.INTER_NEAREST)
            x, y, w, h = x0, y0, x1 - x0, y1 - y0
        region = crop.astype(bool)
        if int(region.sum()) < cfg.min_area:
            continue
        blobs.append(_blob(region, x, y, (height, width)))
    return blobs


def _blob(region: np.ndarray, x: int, y: int, frame_size: tuple[int, int]) -> Blob:
    """The blob of ``region`` (``bool`` crop, not empty) whose top-left pixel is ``(x, y)`` in a frame of ``frame_size``."""
    h, w = region.shape
    mask = np.zeros(frame_size, bool)
    mask[y:y + h, x:x + w] = region
    ys, xs = np.nonzero(region)
    center = np.array([x + xs.mean() + 0.5, y + ys.mean() + 0.5], np.float32)
    contours, _ = cv2.findContours(region.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    points = np.concatenate(contours).reshape(-1, 2) + np.array([x, y])
    (rcx, rcy), (rw, rh), angle = cv2.minAreaRect(points.astype(np.float32))
    rect = ((float(rcx) + 0.5, float(rcy) + 0.5), (float(rw) + 1.0, float(rh) + 1.0), float(angle))
    box = np.array([x + xs.min(), y + ys.min(), x + xs.max() + 1, y + ys.max() + 1], np.float32)
    return Blob(mask=mask, box=box, area=int(ys.size), center=center, rect=rect)


def blob_from_mask(mask: np.ndarray) -> Blob:
    """The blob of a non-empty ``bool [H, W]`` mask at the source size (a part of a region)."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        raise ValueError("blob_from_mask: empty mask")
    y0, y1, x0, x1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    return _blob(mask[y0:y1, x0:x1], x0, y0, mask.shape[:2])


def merge_blobs(parts: list[Blob]) -> Blob:
    """One blob from several (a region split by an occluder); its oriented box spans all parts."""
    if len(parts) == 1:
        return parts[0]
    mask = np.logical_or.reduce([p.mask for p in parts])
    area = int(sum(p.area for p in parts))
    center = sum(p.center * p.area for p in parts) / max(area, 1)
    boxes = np.stack([p.box for p in parts])
    box = np.array([boxes[:, 0].min(), boxes[:, 1].min(), boxes[:, 2].max(), boxes[:, 3].max()], np.float32)
    corners = np.concatenate([cv2.boxPoints(((p.rect[0][0] - 0.5, p.rect[0][1] - 0.5), p.rect[1], p.rect[2])) for p in parts])
    (rcx, rcy), (rw, rh), angle = cv2.minAreaRect(corners.astype(np.float32))
    rect = ((float(rcx) + 0.5, float(rcy) + 0.5), (float(rw), float(rh)), float(angle))
    return Blob(mask=mask, box=box, area=area, center=center.astype(np.float32), rect=rect, class_id=parts[0].class_id)
