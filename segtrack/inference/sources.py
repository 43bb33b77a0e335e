"""Frame sources for inference: named, lazy streams of RGB frames.

A source is one *sequence* (one output ``<seq>.txt``). :func:`open_sources` turns a path into a
list of sources:

- a video file (anything ``cv2.VideoCapture`` decodes) -> one sequence named after the file stem;
- a folder of images (``.png .jpg .jpeg .bmp .tif .tiff .webp``) -> one sequence named after the
  folder. A KITTI sequence folder (``image_02/<seq>/000000.png ...``) is such a folder: when every
  file stem is a number, the number is the frame index, so results line up with KITTI numbering;
  otherwise frames are numbered 0.. in natural sort order (``img2`` before ``img10``);
- a dataset root (a folder holding ``image_02/``) -> one sequence per ``image_02/<seq>`` folder, or
  one per seqmap entry (frames ``first..last``) when ``seqmap`` is given.

Iterating a source yields :class:`Frame` objects one at a time (``image``: ``uint8 [H, W, 3]`` RGB);
nothing holds more than the current frame, so long videos stream in flat memory.

Corrupt frames. A frame that cannot be decoded (an unreadable image file, a missing file inside a
seqmap range, a video frame the decoder rejects) or whose size differs from the sequence's first
frame is *skipped*: it is recorded in ``source.corrupt`` (``CorruptFrame(index, reason)``), passed
to the ``on_corrupt`` callback (inference prints it on stderr) and not yielded. Frame indices are
never renumbered: the frames after a skipped frame keep their true position in the sequence, so a
``<seq>.txt`` written from them simply has no lines for the skipped frame and still lines up with
the video and with ground truth.

Videos: decoding stops after ``max_consecutive_failures`` failed reads in a row (the end of the
stream looks like a run of failures to OpenCV). A failure followed by a good frame is a corrupt
frame. A run of failures that ends the stream *before* the frame count the container announces
(a truncated or partly written file) is an early end, not a row of corrupt frames: it is recorded
in ``source.ended_early`` (:class:`EarlyEnd`: the last frame read, the frames expected, the frames
lost after it). Failures past the announced count are the normal end of the stream. A container
that announces no count cannot end early.

Errors raised when a source is opened or yields nothing: :class:`SourceError` (a ``ValueError``),
or ``FileNotFoundError`` for a missing path; each message names the path and what was expected.
"""

from __future__ import annotations

import os
import re
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, NamedTuple, Sequence

import cv2
import numpy as np

from segtrack.data.seqmap import SeqmapEntry, read_seqmap

IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp"})

# Frame rate written to overlay videos of image folders (KITTI records at 10 Hz).
DEFAULT_FOLDER_FPS = 10.0


class SourceError(ValueError):
    """An input source cannot be used (unreadable, empty, wrong layout). Names the path."""


@dataclass(frozen=True)
class Frame:
    """One decoded frame.

    ``index``: 0-based frame number in its sequence (KITTI file number, or decode position).
    ``image``: ``uint8 [H, W, 3]`` RGB, C-contiguous.
    """

    index: int
    image: np.ndarray

    @property
    def size(self) -> tuple[int, int]:
        """``(height, width)``."""
        return (int(self.image.shape[0]), int(self.image.shape[1]))


class CorruptFrame(NamedTuple):
    index: int
    reason: str


class EarlyEnd(NamedTuple):
    """A video whose decoding stopped before the frames its container announces.

    ``last_frame_read``: index of the last frame decoded (``-1``: none); ``expected``: the frames
    the source should have given (the container's count, capped by ``max_frames``); ``lost``: the
    frames after ``last_frame_read`` that were never read (``expected - last_frame_read - 1``).
    """

    last_frame_read: int
    expected: int
    lost: int

    def warning(self, path: str | os.PathLike, frames_read: int) -> str:
        """One console line: the file, where decoding stopped, frames read of those expected."""
        return (
            f"warning: {path}: the video ends early: decoding stopped after frame {self.last_frame_read}; "
            f"{frames_read} of {self.expected} frames read, {self.expected - frames_read} lost"
        )


CorruptCallback = Callable[["FrameSource", CorruptFrame], None]


class FrameSource(ABC):
    """A named sequence of frames, read lazily. Iterate it once per run.

    Attributes: ``name`` (the sequence name, used for ``<name>.txt``), ``path``, ``fps`` (frame
    rate of the source, for the overlay video), ``corrupt`` (frames skipped during the last
    iteration), ``on_corrupt`` (called for each skipped frame as it is found), ``ended_early``
    (an :class:`EarlyEnd` when the last iteration stopped before the announced end, else ``None``).
    """

    def __init__(self, name: str, path: Path, fps: float, max_frames: int | None = None) -> None:
        if max_frames is not None and max_frames < 1:
            raise SourceError(f"max_frames must be a positive number of frames, got {max_frames}")
        self.name = name
        self.path = path
        self.fps = fps
        self.max_frames = max_frames
        self.corrupt: list[CorruptFrame] = []
        self.on_corrupt: CorruptCallback | None = None
        self.ended_early: EarlyEnd | None = None
        self._size: tuple[int, int] | None = None

    @abstractmethod
    def expected_frames(self) -> int | None:
        """Number of frames the source announces (``None`` when unknown); for progress and ETA."""

    @abstractmethod
    def _frames(self) -> Iterator[Frame]:
        """Decoded frames in order; call :meth:`_skip` for each frame that cannot be used."""

    def __iter__(self) -> Iterator[Frame]:
        self.corrupt = []
        self.ended_early = None
        self._size = None
        yielded = 0
        # Subclasses apply max_frames to frames *attempted* (skipped ones count): --max-frames
        # limits how far into the sequence we read, not how many good frames come out.
        for frame in self._frames():
            if self._size is None:
                self._size = frame.size
            elif frame.size != self._size:
                self._skip(
                    frame.index,
                    f"size {frame.size[0]}x{frame.size[1]} differs from the sequence's first frame "
                    f"({self._size[0]}x{self._size[1]})",
                )
                continue
            yielded += 1
            yield frame
        if yielded == 0:
            detail = f"; {len(self.corrupt)} frame(s) could not be decoded" if self.corrupt else ""
            if self.ended_early is not None:
                detail += f"; decoding stopped at frame {self.ended_early.last_frame_read + 1} of {self.ended_early.expected}"
            raise SourceError(f"{self.path}: no readable frames in sequence {self.name!r}{detail}")

    @property
    def frame_size(self) -> tuple[int, int] | None:
        """``(height, width)`` of the first good frame of the current iteration."""
        return self._size

    def _skip(self, index: int, reason: str) -> None:
        item = CorruptFrame(index, reason)
        self.corrupt.append(item)
        if self.on_corrupt is not None:
            self.on_corrupt(self, item)

    def _limit(self, count: int | None) -> int | None:
        if self.max_frames is None:
            return count
        return self.max_frames if count is None else min(count, self.max_frames)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, path={str(self.path)!r})"


class VideoSource(FrameSource):
    """A video file read with ``cv2.VideoCapture`` (frames numbered by decode position from 0)."""

    def __init__(self, path: str | os.PathLike, max_frames: int | None = None, max_consecutive_failures: int = 25) -> None:
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"{path}: video file not found")
        if not path.is_file():
            raise SourceError(f"{path}: expected a video file")
        cap = cv2.VideoCapture(str(path))
        try:
            if not cap.isOpened():
                raise SourceError(f"{path}: OpenCV cannot open this file as a video (unreadable or not a video)")
            count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
            fps = float(cap.get(cv2.CAP_PROP_FPS))
        finally:
            cap.release()
        if count == 0:
            raise SourceError(f"{path}: the video has zero frames")
        super().__init__(path.stem, path, fps if fps > 0 else 25.0, max_frames)
        self._count = count if count > 0 else None
        self.max_consecutive_failures = max_consecutive_failures

    def expected_frames(self) -> int | None:
        return self._limit(self._count)

    def _frames(self) -> Iterator[Frame]:
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            raise SourceError(f"{self.path}: OpenCV cannot open this file as a video")
        limit = self._limit(None)
        expected = self.expected_frames()
        try:
            index = 0
            last_read = -1
            pending: list[int] = []  # failed positions not yet known to be corrupt frames
            while limit is None or index < limit:
                ok = cap.grab()
                image = None
                if ok:
                    ok, image = cap.retrieve()
                if ok and image is not None and image.size > 0:
                    # A good frame after failures: those failures were corrupt frames.
                    for bad in pending:
                        self._skip(bad, "the decoder could not decode this video frame")
                    pending.clear()
                    last_read = index
                    yield Frame(index, _to_rgb(image))
                else:
                    pending.append(index)
                    if len(pending) >= self.max_consecutive_failures:
                        break
                index += 1
            # Failures up to the end of the stream: inside the announced length they are where
            # decoding stopped (the frames after it are lost, not corrupt), past it the normal end.
            if expected is not None and last_read + 1 < expected:
                self.ended_early = EarlyEnd(last_read, expected, expected - last_read - 1)
        finally:
            cap.release()


class ImageFolderSource(FrameSource):
    """A folder of image files, one frame per file (see the module docstring for numbering).

    ``frame_range`` (inclusive ``(first, last)``, from a seqmap) restricts the frames read; a
    frame number inside the range without a file is reported as a corrupt (missing) frame.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        name: str | None = None,
        frame_range: tuple[int, int] | None = None,
        fps: float = DEFAULT_FOLDER_FPS,
        max_frames: int | None = None,
    ) -> None:
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"{path}: image folder not found")
        if not path.is_dir():
            raise SourceError(f"{path}: expected a folder of images")
        files = [p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES]
        if not files:
            raise SourceError(f"{path}: the folder holds no image files ({', '.join(sorted(IMAGE_SUFFIXES))})")
        super().__init__(name or path.name, path, fps, max_frames)
        numbered = all(p.stem.isdigit() for p in files)
        if numbered:
            by_index: dict[int, Path] = {}
            for p in files:
                idx = int(p.stem)
                if idx in by_index:
                    raise SourceError(f"{path}: two files give frame {idx}: {by_index[idx].name} and {p.name}")
                by_index[idx] = p
        else:
            by_index = {i: p for i, p in enumerate(sorted(files, key=_natural_key))}
        if frame_range is not None:
            first, last = frame_range
            indices: list[int] = list(range(first, last + 1))
            if not any(i in by_index for i in indices):
                raise SourceError(f"{path}: no image files for frames {first}..{last} of sequence {self.name!r}")
        else:
            indices = sorted(by_index)
        self._files = by_index
        self._indices = indices

    def expected_frames(self) -> int | None:
        return self._limit(len(self._indices))

    def _frames(self) -> Iterator[Frame]:
        limit = self._limit(None)
        for n, index in enumerate(self._indices):
            if limit is not None and n >= limit:
                break
            file = self._files.get(index)
            if file is None:
                self._skip(index, f"no image file for frame {index} in {self.path}")
                continue
            image = cv2.imread(str(file), cv2.IMREAD_COLOR)
            if image is None or image.size == 0:
                self._skip(index, f"{file}: cannot decode the image file")
                continue
            yield Frame(index, _to_rgb(image))


def open_sources(
    path: str | os.PathLike,
    seqmap: str | os.PathLike | None = None,
    max_frames: int | None = None,
) -> list[FrameSource]:
    """Sources for ``path`` (see the module docstring); ``max_frames`` limits each sequence.

    Raises ``FileNotFoundError`` for a missing path, :class:`SourceError` for a path that is none
    of the supported kinds, or a seqmap given with something other than a dataset root.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: source not found (expected a video file, an image folder or a dataset root)")
    if path.is_file():
        if seqmap is not None:
            raise SourceError(f"--seqmap applies to a dataset root with image_02/, but {path} is a file")
        return [VideoSource(path, max_frames=max_frames)]
    image_root = path / "image_02"
    if image_root.is_dir():
        return _dataset_sources(path, image_root, seqmap, max_frames)
    if seqmap is not None:
        raise SourceError(f"--seqmap applies to a dataset root, but {path} has no image_02/ folder")
    if (path / "instances_txt").is_dir() or (path / "seqmaps").is_dir():
        # An annotations-only dataset (e.g. ../shared/data/kitti_mots): say what is missing rather
        # than treating it as an empty image folder.
        raise SourceError(
            f"{path}: a dataset root without images; expected the KITTI layout "
            f"{path / 'image_02'}/<seq>/<frame:06d>.png (render frames with `segtrack synth replay`)"
        )
    return [ImageFolderSource(path, max_frames=max_frames)]


def sources_to_run(
    source: str | os.PathLike | Sequence[FrameSource],
    seqmap: str | os.PathLike | None = None,
    max_frames: int | None = None,
) -> list[FrameSource]:
    """The sequences a run writes: ``source`` opened with :func:`open_sources` (or a list of
    sources as given), refused when there is none or when two share a name (each sequence
    writes its own ``<seq>.txt``)."""
    sources = list(source) if isinstance(source, (list, tuple)) else open_sources(source, seqmap, max_frames)
    if not sources:
        raise ValueError(f"{source}: no sequences to run")
    names = [s.name for s in sources]
    if len(set(names)) != len(names):
        raise ValueError(f"{source}: sequence names repeat ({names}); each needs its own <seq>.txt")
    return sources


def _dataset_sources(
    root: Path, image_root: Path, seqmap: str | os.PathLike | None, max_frames: int | None
) -> list[FrameSource]:
    if seqmap is not None:
        entries: list[SeqmapEntry] = read_seqmap(seqmap)
        sources: list[FrameSource] = []
        for entry in entries:
            seq_dir = image_root / entry.name
            if not seq_dir.is_dir():
                raise SourceError(f"{seqmap}: sequence {entry.name} has no image folder {seq_dir}")
            sources.append(
                ImageFolderSource(seq_dir, entry.name, (entry.first_frame, entry.last_frame), max_frames=max_frames)
            )
        return sources
    seq_dirs = sorted(p for p in image_root.iterdir() if p.is_dir())
    if not seq_dirs:
        raise SourceError(f"{image_root}: no sequence folders in the dataset root {root}")
    return [ImageFolderSource(d, d.name, max_frames=max_frames) for d in seq_dirs]


def _to_rgb(bgr: np.ndarray) -> np.ndarray:
    """OpenCV's BGR (or grey, or BGRA) image -> ``uint8 [H, W, 3]`` RGB."""
    if bgr.ndim == 2:
        return cv2.cvtColor(bgr, cv2.COLOR_GRAY2RGB)
    if bgr.shape[2] == 4:
        return cv2.cvtColor(bgr, cv2.COLOR_BGRA2RGB)
    return np.ascontiguousarray(bgr[:, :, ::-1])


def _natural_key(p: Path) -> list:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", p.name)]
