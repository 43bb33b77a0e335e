"""Writers for tracker output: KITTI MOTS txt, PNG instance maps, overlay video.

All writers take the tracker's per-frame output, a sequence of objects with the
:class:`segtrack.tracking.TrackedObject` fields ``track_id: int``, ``class_id: int``,
``score: float``, ``mask: bool [H, W]`` (disjoint within a frame) and ``box: float32 [4]``
(``x1, y1, x2, y2``), at the *source* resolution. A ``TrackedObject`` also carries its mask as
a box crop (``crop``, a :class:`segtrack.tracking.MaskCrop`); the writers use the crop, so their
cost follows the objects' size and no frame-sized mask is built (RLE straight from the crop).

- :class:`MotsTxtWriter`: ``<seq>.txt`` lines ``frame track_id class_id H W rle`` (0-based
  frames, KITTI MOTS), appended frame by frame (``segtrack.tracking.tracked_to_mots``);
  readable by ``segtrack.data.read_mots_txt(validate=True)``.
- :class:`PngInstanceWriter`: ``<dir>/<frame:06d>.png`` 16-bit maps, pixel =
  ``class_id * 1000 + track_id`` (0 background), the KITTI MOTS PNG convention; so track ids must
  stay below 1000 per sequence for this format (a larger id raises ``ValueError``; the txt has
  no such limit).
- :class:`OverlayRenderer` (from :mod:`segtrack.pipeline.overlay`, shared with the validation
  panels of training): draws masks in a colour per track id (:func:`track_color`, stable
  across frames and runs), a contour, an ``id class`` label, and optionally each track's
  trajectory (its box centres over the last ``trail_length`` frames).
- :class:`OverlayVideoWriter`: an ``mp4v`` MP4 through ``cv2.VideoWriter``.
- :func:`write_overlay_video` (what the demo calls): renders ``frames`` (RGB ``uint8 [H, W, 3]``
  arrays or :class:`~segtrack.inference.sources.Frame`) with ``tracked_per_frame`` (one list of
  tracked objects per frame) into an overlay video at ``path``, atomically (written to a hidden
  temporary ``.mp4`` beside it, renamed at the end; nothing is left behind on error).

Inside ``track_source`` the writers write into the temporary output folder that
``atomic_directory`` moves into place at the end, so they need no atomicity of their own there.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import IO, Any, Iterable, Sequence

import cv2
import numpy as np

from segtrack.data.mots_txt import format_mots_line
from segtrack.pipeline.overlay import OverlayRenderer, TrackedLike, track_color
from segtrack.tracking.output import object_crop, tracked_to_mots

#: Largest track id the PNG instance format can hold (``class_id * 1000 + track_id``).
PNG_MAX_TRACK_ID = 999
_END = object()  # sentinel: an iterator is exhausted


class MotsTxtWriter:
    """Append one frame's objects at a time to a KITTI MOTS txt file (0-based frames)."""

    def __init__(self, path: str | os.PathLike, frame_base: int = 0) -> None:
        self.path = Path(path)
        self.frame_base = frame_base
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._handle: IO[str] | None = open(self.path, "w", encoding="utf-8")
        self.lines = 0

    def write_frame(self, frame: int, objects: Sequence[TrackedLike], height: int, width: int) -> int:
        """Write the objects of ``frame``; returns the number of lines written."""
        if self._handle is None:
            raise ValueError(f"{self.path}: writer is closed")
        # tracked_to_mots checks what the evaluators require: disjoint masks, unique ids, sizes.
        rows = tracked_to_mots(frame, objects, height, width)  # type: ignore[arg-type]
        for row in rows:
            self._handle.write(format_mots_line(row, self.frame_base) + "\n")
        self.lines += len(rows)
        return len(rows)

    def close(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None

    def __enter__(self) -> "MotsTxtWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def instance_map(objects: Sequence[TrackedLike], height: int, width: int) -> np.ndarray:
    """``uint16 [H, W]`` map, pixel = ``class_id * 1000 + track_id`` (0 = background)."""
    out = np.zeros((height, width), np.uint16)
    for obj in objects:
        if not 1 <= obj.track_id <= PNG_MAX_TRACK_ID:
            raise ValueError(
                f"track id {obj.track_id} does not fit the PNG instance format (class_id * 1000 + id needs "
                f"1 <= id <= {PNG_MAX_TRACK_ID}); write the txt only (no --png) for sequences with more tracks"
            )
        mask = object_crop(obj)
        if mask.size != (height, width):
            raise ValueError(f"track {obj.track_id}: mask of a {mask.height} x {mask.width} frame, expected {height} x {width}")
        h, w = mask.crop.shape
        # Only the crop is touched: the map's cost follows the objects' size.
        out[mask.y : mask.y + h, mask.x : mask.x + w][mask.crop] = obj.class_id * 1000 + obj.track_id
    return out


class PngInstanceWriter:
    """``<directory>/<frame:06d>.png`` 16-bit instance maps (see :func:`instance_map`)."""

    def __init__(self, directory: str | os.PathLike) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)

    def write_frame(self, frame: int, objects: Sequence[TrackedLike], height: int, width: int) -> Path:
        path = self.directory / f"{frame:06d}.png"
        if not cv2.imwrite(str(path), instance_map(objects, height, width)):
            raise OSError(f"{path}: cv2.imwrite failed to write the instance map")
        return path


class OverlayVideoWriter:
    """Write RGB frames to an ``mp4v`` MP4 file (``cv2.VideoWriter``)."""

    def __init__(self, path: str | os.PathLike, fps: float, size: tuple[int, int]) -> None:
        """``size`` = ``(height, width)`` of every frame."""
        self.path = Path(path)
        if fps <= 0:
            raise ValueError(f"{self.path}: fps must be positive, got {fps}")
        self.size = size
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer: cv2.VideoWriter | None = cv2.VideoWriter(
            str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (size[1], size[0])
        )
        if not self._writer.isOpened():
            raise OSError(f"{self.path}: cv2.VideoWriter cannot write an mp4v video here")
        self.frames = 0

    def write(self, image: np.ndarray) -> None:
        """``image``: ``uint8 [H, W, 3]`` RGB of the writer's size."""
        if self._writer is None:
            raise ValueError(f"{self.path}: writer is closed")
        if image.shape != (self.size[0], self.size[1], 3):
            raise ValueError(f"{self.path}: frame shape {tuple(image.shape)} differs from the video's {self.size + (3,)}")
        self._writer.write(np.ascontiguousarray(image[:, :, ::-1]))
        self.frames += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None

    def __enter__(self) -> "OverlayVideoWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def write_overlay_video(
    frames: Iterable[Any],
    tracked_per_frame: Iterable[Sequence[TrackedLike]],
    path: str | os.PathLike,
    fps: float,
    trajectories: bool = False,
) -> int:
    """Render ``frames`` with their tracker output into ``path`` (an MP4), atomically.

    ``frames``: RGB ``uint8 [H, W, 3]`` arrays or ``Frame`` objects (``.image``), all one size;
    ``tracked_per_frame``: the tracked objects of each frame, in the same order (both may be
    generators: one frame is held at a time). Raises ``ValueError`` when the two differ in length
    or no frame is given. Returns the number of frames written.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    # cv2 picks the container from the extension, so the temporary name must end in .mp4.
    fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=".tmp.mp4", dir=target.parent)
    os.close(fd)
    renderer = OverlayRenderer(trajectories=trajectories)
    writer: OverlayVideoWriter | None = None
    try:
        frame_iter, tracked_iter = iter(frames), iter(tracked_per_frame)
        count = 0
        for item in frame_iter:
            image = getattr(item, "image", item)
            try:
                objects = next(tracked_iter)
            except StopIteration:
                raise ValueError(f"{target}: tracked_per_frame ended after {count} frames but more frames followed") from None
            if writer is None:
                writer = OverlayVideoWriter(tmp, fps, (int(image.shape[0]), int(image.shape[1])))
            writer.write(renderer.render(image, objects))
            count += 1
        if next(tracked_iter, _END) is not _END:
            raise ValueError(f"{target}: tracked_per_frame has more entries than the {count} frames")
        if writer is None:
            raise ValueError(f"{target}: no frames to write")
        writer.close()
        os.replace(tmp, target)
        return count
    except BaseException:
        if writer is not None:
            writer.close()
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
