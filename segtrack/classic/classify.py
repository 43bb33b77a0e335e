"""Stage 3: car or pedestrian, from the size and shape of a region's oriented box.

No appearance model: a pedestrian is a *small*, *upright*, *elongated* region. A region is a
pedestrian when all three hold:

- its area is at most ``pedestrian_max_area`` of the frame (cars seen from above, as in a
  parking-lot camera, are long and may stand upright in the image, but they are large);
- its oriented box (``cv2.minAreaRect``) is at least ``pedestrian_min_elongation`` times as long
  as it is wide (a person is 2-4 times taller than wide; a car seen from the side is wider
  than tall, which the tilt test catches);
- the box's long side is within ``pedestrian_max_tilt`` degrees of the image vertical.

Everything else is a car. A track's class is the majority of its regions' votes (ties to the
first vote), so a single odd region (two objects merged, a fragment) does not change it.
"""

from __future__ import annotations

import math

from segtrack.classic.blobs import Blob
from segtrack.classic.config import ClassifyConfig
from segtrack.data import CAR, PEDESTRIAN


def long_axis_tilt(rect: tuple[tuple[float, float], tuple[float, float], float]) -> tuple[float, float]:
    """``(elongation, tilt)`` of an oriented box: long / short side, and degrees from the vertical."""
    (_, _), (w, h), angle = rect
    long_side, short_side = max(w, h), max(min(w, h), 1e-6)
    # cv2.minAreaRect's angle is the direction of the side it calls width.
    direction = math.radians(angle if w >= h else angle + 90.0)
    tilt = math.degrees(math.acos(min(1.0, abs(math.sin(direction)))))
    return long_side / short_side, tilt


def classify_blob(blob: Blob, frame_area: int, cfg: ClassifyConfig) -> int:
    elongation, tilt = long_axis_tilt(blob.rect)
    small = blob.area <= cfg.pedestrian_max_area * frame_area
    if small and elongation >= cfg.pedestrian_min_elongation and tilt <= cfg.pedestrian_max_tilt:
        return PEDESTRIAN
    return CAR


def classify_blobs(blobs: list[Blob], frame_size: tuple[int, int], cfg: ClassifyConfig) -> None:
    """Set ``class_id`` of every blob in place."""
    area = int(frame_size[0]) * int(frame_size[1])
    for blob in blobs:
        blob.class_id = classify_blob(blob, area, cfg)
