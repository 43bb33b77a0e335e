"""Distance and warnings drawn on an overlay frame (OpenCV, BGR ``uint8`` images, in place)."""

from __future__ import annotations

import cv2
import numpy as np

from segtrack.geometry.stage import ObjectGeometry

WARNING_COLOUR = (0, 0, 255)  # red, as the seed marks warned vehicles
TEXT_COLOUR = (255, 255, 255)


def draw_geometry(image: np.ndarray, masks: np.ndarray, objects: list[ObjectGeometry], track_ids: list[int]) -> np.ndarray:
    """Label each object's box with its distance (and warning kinds), boxes of warned objects in red.

    ``masks`` (``bool [N, H, W]``) and ``track_ids`` are the frame's tracker outputs; ``objects``
    the geometry stage's output for that frame (objects without geometry are left alone).
    """
    index = {tid: k for k, tid in enumerate(track_ids)}
    for obj in objects:
        k = index.get(obj.track_id)
        if k is None:
            continue
        ys, xs = np.nonzero(masks[k])
        if ys.size == 0:
            continue
        x1, y1, x2, y2 = int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())
        text = f"{obj.distance:.1f} m" + (" " + ",".join(obj.warnings) if obj.warnings else "")
        if obj.warnings:
            cv2.rectangle(image, (x1, y1), (x2, y2), WARNING_COLOUR, 2)
        (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
        ty = max(y1 - 3, th + 2)
        cv2.rectangle(image, (x1, ty - th - 2), (x1 + tw + 2, ty + 2), WARNING_COLOUR if obj.warnings else (40, 40, 40), -1)
        cv2.putText(image, text, (x1 + 1, ty), cv2.FONT_HERSHEY_SIMPLEX, 0.45, TEXT_COLOUR, 1, cv2.LINE_AA)
    return image
