"""Tracks drawn over frames: the overlay video of ``segtrack track`` and the validation panels.

:class:`OverlayRenderer` draws each tracked mask in a colour per track id (:func:`track_color`,
stable across frames and runs), a contour, an ``id class`` label, and optionally each track's
trajectory (its box centres over the last ``trail_length`` frames).
"""

from __future__ import annotations

import colorsys
from collections import deque
from typing import Protocol, Sequence

import cv2
import numpy as np

from segtrack.data.mots_objects import CLASS_NAMES
from segtrack.tracking.output import object_crop


class TrackedLike(Protocol):
    """What writers and renderers read of a tracked object (:class:`segtrack.tracking.TrackedObject`
    also has ``crop``, its mask as a box crop, which they use when present)."""

    track_id: int
    class_id: int
    score: float
    mask: np.ndarray
    box: np.ndarray


def track_color(track_id: int) -> tuple[int, int, int]:
    """A vivid RGB colour for ``track_id``; neighbouring ids get far-apart hues (golden ratio)."""
    hue = (track_id * 0.618033988749895) % 1.0
    r, g, b = colorsys.hsv_to_rgb(hue, 0.85, 1.0)
    return (int(r * 255), int(g * 255), int(b * 255))


class OverlayRenderer:
    """Draws tracker output on RGB frames; keeps trajectory state across frames of one sequence."""

    def __init__(self, alpha: float = 0.45, trajectories: bool = False, trail_length: int = 30) -> None:
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"alpha must be in [0, 1], got {alpha}")
        if trail_length < 2:
            raise ValueError(f"trail_length must be >= 2, got {trail_length}")
        self.alpha = alpha
        self.trajectories = trajectories
        self.trail_length = trail_length
        self._trails: dict[int, deque[tuple[int, int]]] = {}
        self._last_seen: dict[int, int] = {}
        self._frame = 0

    def render(self, image: np.ndarray, objects: Sequence[TrackedLike]) -> np.ndarray:
        """``image``: ``uint8 [H, W, 3]`` RGB (not modified). Returns the overlay, same shape."""
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"render expects a uint8 [H, W, 3] RGB image, got {image.dtype} {tuple(image.shape)}")
        out = image.copy()
        h, w = image.shape[:2]
        scale = max(0.35, min(h, w) / 900.0)
        thickness = max(1, int(round(scale * 2)))
        for obj in objects:
            mask = object_crop(obj)
            if mask.size != (h, w):
                raise ValueError(f"track {obj.track_id}: mask shape {mask.size} differs from the image's {(h, w)}")
            colour = np.array(track_color(obj.track_id), np.float32)
            if mask.area:
                ch, cw = mask.crop.shape
                patch = out[mask.y : mask.y + ch, mask.x : mask.x + cw]
                patch[mask.crop] = (patch[mask.crop].astype(np.float32) * (1.0 - self.alpha) + colour * self.alpha).astype(np.uint8)
                # findContours pads its input with zeros, so on the crop (all foreground inside,
                # zeros around it in the frame) it traces the frame's contours, shifted by the offset.
                contours, _ = cv2.findContours(
                    mask.crop.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE, offset=(mask.x, mask.y)
                )
                cv2.drawContours(out, contours, -1, tuple(int(c) for c in colour), thickness)
        if self.trajectories:
            self._draw_trails(out, objects, thickness)
        for obj in objects:
            self._draw_label(out, obj, scale, thickness)
        self._frame += 1
        return out

    def _draw_label(self, out: np.ndarray, obj: TrackedLike, scale: float, thickness: int) -> None:
        x1, y1 = float(obj.box[0]), float(obj.box[1])
        text = f"{obj.track_id} {CLASS_NAMES.get(int(obj.class_id), str(obj.class_id))}"
        font = cv2.FONT_HERSHEY_SIMPLEX
        (tw, th), base = cv2.getTextSize(text, font, scale, max(1, thickness - 1))
        h, w = out.shape[:2]
        x = int(min(max(0.0, x1), max(0, w - tw - 2)))
        y = int(min(max(float(th + base), y1), float(h - 1)))
        colour = track_color(obj.track_id)
        cv2.rectangle(out, (x, y - th - base), (x + tw + 2, y), colour, -1)
        cv2.putText(out, text, (x + 1, y - base), font, scale, (0, 0, 0), max(1, thickness - 1), cv2.LINE_AA)

    def _draw_trails(self, out: np.ndarray, objects: Sequence[TrackedLike], thickness: int) -> None:
        for obj in objects:
            cx = int(round((float(obj.box[0]) + float(obj.box[2])) / 2.0))
            cy = int(round((float(obj.box[1]) + float(obj.box[3])) / 2.0))
            self._trails.setdefault(obj.track_id, deque(maxlen=self.trail_length)).append((cx, cy))
            self._last_seen[obj.track_id] = self._frame
        # Forget tracks unseen for a whole trail length so the state stays bounded on long videos.
        for tid in [t for t, seen in self._last_seen.items() if self._frame - seen >= self.trail_length]:
            del self._trails[tid], self._last_seen[tid]
        for tid, trail in self._trails.items():
            if len(trail) >= 2:
                pts = np.array(trail, np.int32).reshape(-1, 1, 2)
                cv2.polylines(out, [pts], False, track_color(tid), thickness, cv2.LINE_AA)

    @property
    def active_trails(self) -> int:
        return len(self._trails)
