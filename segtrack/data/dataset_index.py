"""Index of a MOTS dataset on disk: which sequences, how many frames, where images and labels are.

Layouts accepted for ``root`` (see ``docs/architecture.md``)::

    ROOT/image_02/<seq>/<frame:06d>.png      RGB frames (optional: stats need none)
    ROOT/instances_txt/<seq>.txt             KITTI MOTS text annotations, or
    ROOT/instances/<seq>/<frame:06d>.png     PNG instance maps (used when there is no text file)
    ROOT/<seq>.txt                           a bare folder of annotation files (``--annotations``)

The sequences are the seqmap's (in its order) when one is given, else every annotated sequence
found (sorted), else every image folder. A sequence's frames are ``first..last`` of its seqmap
entry; without a seqmap ``0..n-1`` where ``n`` is the number of images, or, without images, the
last annotated frame + 1.

No torch here: ``segtrack stats`` and the tracker import this module.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Sequence

from segtrack.data.errors import DatasetLayoutError
from segtrack.data.mots_objects import MotsSequence
from segtrack.data.mots_txt import read_mots_txt
from segtrack.data.png_format import read_png_sequence
from segtrack.data.seqmap import SeqmapEntry, read_seqmap
from segtrack.data.validation import check_frame_base, validate_sequence

IMAGE_LAYOUT = "image_02/<seq>/<frame:06d>.png"
_FRAME_FILE = re.compile(r"^(\d{6})\.png$")


@dataclass(frozen=True)
class SequenceInfo:
    """One sequence of the index. Frames are ``first_frame..last_frame`` (inclusive, 0-based)."""

    name: str
    first_frame: int
    last_frame: int
    annotation_path: Path | None  # a .txt file, or a folder of PNG maps, or None (unlabelled)
    image_dir: Path | None  # None when the dataset has no image folder for this sequence

    @property
    def num_frames(self) -> int:
        return self.last_frame - self.first_frame + 1

    @property
    def frames(self) -> range:
        return range(self.first_frame, self.last_frame + 1)


def _image_frames(image_dir: Path) -> list[int]:
    return sorted(int(m.group(1)) for p in os.scandir(image_dir) if (m := _FRAME_FILE.match(p.name)))


class MotsDatasetIndex:
    """Sequences, frame ranges, image paths and (cached, validated) annotations of one dataset.

    ``root`` is a dataset root or a folder of ``<seq>.txt``; ``seqmap`` is a seqmap file, a list
    of :class:`SeqmapEntry` (frames numbered as in the files, i.e. from ``frame_base``), or ``None``.
    Frame ranges and annotations are 0-based inside the index. Annotations are parsed and
    validated (including that every annotated frame lies in the sequence's frame range) the first time
    :meth:`annotations` asks for a sequence, then kept. Raises :class:`DatasetLayoutError` when
    ``root`` is missing, holds neither annotations nor images, or lacks a seqmap sequence.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        seqmap: str | os.PathLike | Sequence[SeqmapEntry] | None = None,
        frame_base: int = 0,
    ) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetLayoutError(f"{self.root}: dataset folder not found")
        self.frame_base = frame_base
        self.annotation_dir, self.annotation_kind = self._find_annotations()
        image_root = self.root / "image_02"
        self.image_root: Path | None = image_root if image_root.is_dir() else None
        if self.annotation_dir is None and self.image_root is None:
            raise DatasetLayoutError(
                f"{self.root}: no annotations (instances_txt/<seq>.txt, instances/<seq>/, or <seq>.txt) "
                f"and no images ({IMAGE_LAYOUT}) found"
            )
        if seqmap is None:
            self.seqmap_path: Path | None = None
            entries = None
        elif isinstance(seqmap, (str, os.PathLike)):
            self.seqmap_path = Path(seqmap)
            entries = read_seqmap(seqmap)
        else:
            self.seqmap_path = None
            entries = list(seqmap)
        self._cache: dict[str, MotsSequence] = {}
        self._image_frames: dict[str, list[int]] = {}
        self.infos: dict[str, SequenceInfo] = {}
        names = [e.name for e in entries] if entries is not None else self._found_sequences()
        # Seqmap lines use the files' own numbering (1-based for MOTSChallenge, as `segtrack eval`
        # reads them: length = last + 1 - frame_base); the index works 0-based.
        ranges = {e.name: (e.first_frame - frame_base, e.last_frame - frame_base) for e in entries or []}
        for e in entries or []:
            if e.first_frame < frame_base:
                raise DatasetLayoutError(
                    f"{self.seqmap_path or 'seqmap'}: sequence {e.name} starts at frame {e.first_frame}, "
                    f"below the first frame number {frame_base} (frame_base={frame_base})"
                )
        for name in names:
            self.infos[name] = self._make_info(name, ranges.get(name))

    # -- discovery -------------------------------------------------------------------------

    def _find_annotations(self) -> tuple[Path | None, Literal["txt", "png"] | None]:
        if (self.root / "instances_txt").is_dir():
            return self.root / "instances_txt", "txt"
        if any(self.root.glob("*.txt")):
            return self.root, "txt"
        if (self.root / "instances").is_dir():
            return self.root / "instances", "png"
        return None, None

    def _annotation_names(self) -> list[str]:
        if self.annotation_dir is None:
            return []
        if self.annotation_kind == "txt":
            return sorted(p.stem for p in self.annotation_dir.glob("*.txt"))
        return sorted(p.name for p in self.annotation_dir.iterdir() if p.is_dir())

    def _found_sequences(self) -> list[str]:
        names = self._annotation_names()
        if names:
            return names
        if self.image_root is not None:
            names = sorted(p.name for p in self.image_root.iterdir() if p.is_dir())
        if not names:
            raise DatasetLayoutError(f"{self.root}: no sequence found (no <seq>.txt and no {IMAGE_LAYOUT})")
        return names

    def _annotation_path(self, name: str) -> Path | None:
        if self.annotation_dir is None:
            return None
        path = self.annotation_dir / (f"{name}.txt" if self.annotation_kind == "txt" else name)
        if not path.exists():
            # With an annotation folder present, a listed sequence without labels is a mistake
            # (wrong root or seqmap), not an unlabelled sequence.
            raise DatasetLayoutError(f"{path}: annotations of sequence {name} not found")
        return path

    def _make_info(self, name: str, frame_range: tuple[int, int] | None) -> SequenceInfo:
        annotation_path = self._annotation_path(name)
        image_dir = None
        if self.image_root is not None and (self.image_root / name).is_dir():
            image_dir = self.image_root / name
        if frame_range is not None:
            first, last = frame_range
        elif image_dir is not None:
            frames = self._frames_in(name, image_dir)
            first, last = 0, len(frames) - 1
        elif annotation_path is not None:
            seq = self._load(name, annotation_path, None)
            first, last = 0, max(seq.frames, default=-1)
            # Only the annotations say how long the sequence is: a 1-based file (no frame 0)
            # would count one frame too many.
            check_frame_base(seq, (first, last), self.frame_base, "annotations")
        else:
            raise DatasetLayoutError(
                f"sequence {name}: no annotations and no images; expected {self.root / IMAGE_LAYOUT}"
            )
        if last < first:
            raise DatasetLayoutError(f"sequence {name}: no frames (no images and no annotated frame)")
        return SequenceInfo(name, first, last, annotation_path, image_dir)

    def _frames_in(self, name: str, image_dir: Path) -> list[int]:
        if name not in self._image_frames:
            self._image_frames[name] = _image_frames(image_dir)
        return self._image_frames[name]

    # -- queries ---------------------------------------------------------------------------

    @property
    def sequences(self) -> list[str]:
        """Sequence names in seqmap order (or sorted when there is no seqmap)."""
        return list(self.infos)

    def __len__(self) -> int:
        return len(self.infos)

    def __contains__(self, name: object) -> bool:
        return name in self.infos

    def info(self, name: str) -> SequenceInfo:
        try:
            return self.infos[name]
        except KeyError:
            raise KeyError(f"sequence {name!r} is not in the index of {self.root} (has {self.sequences})") from None

    def num_frames(self, name: str) -> int:
        return self.info(name).num_frames

    def frame_range(self, name: str) -> tuple[int, int]:
        """``(first, last)`` frame, inclusive, 0-based."""
        info = self.info(name)
        return info.first_frame, info.last_frame

    def has_annotations(self, name: str) -> bool:
        return self.info(name).annotation_path is not None

    def image_dir(self, name: str) -> Path:
        """The sequence's image folder; :class:`DatasetLayoutError` naming the layout if absent."""
        info = self.info(name)
        if info.image_dir is None:
            raise DatasetLayoutError(
                f"{self.root / 'image_02' / name}: image folder of sequence {name} not found; "
                f"expected the KITTI layout {IMAGE_LAYOUT} under {self.root}"
            )
        return info.image_dir

    def image_path(self, name: str, frame: int) -> Path:
        """Path of one frame's image; :class:`DatasetLayoutError` if the file is not there."""
        path = self.image_dir(name) / f"{frame:06d}.png"
        if not path.is_file():
            raise DatasetLayoutError(f"{path}: image of frame {frame} not found (layout {IMAGE_LAYOUT})")
        return path

    def check_images(self) -> None:
        """Every sequence has an image folder holding every frame of its range, else raise."""
        for name in self.sequences:
            image_dir = self.image_dir(name)
            have = set(self._frames_in(name, image_dir))
            missing = [f for f in self.info(name).frames if f not in have]
            if missing:
                raise DatasetLayoutError(
                    f"{image_dir}: {len(missing)} frame image(s) missing, first {missing[0]:06d}.png "
                    f"(layout {IMAGE_LAYOUT})"
                )

    def annotations(self, name: str) -> MotsSequence:
        """Parsed, validated annotations (cached). Unlabelled sequences give an empty sequence."""
        info = self.info(name)
        return self._load(name, info.annotation_path, (info.first_frame, info.last_frame))

    def _load(self, name: str, path: Path | None, frame_range: tuple[int, int] | None) -> MotsSequence:
        if name in self._cache:
            return self._cache[name]
        if path is None:
            seq = MotsSequence(name=name, frames={}, path=None)
        elif self.annotation_kind == "png":
            seq = read_png_sequence(path, name)
            if frame_range is not None:
                check_frame_base(seq, frame_range, self.frame_base, "annotations")
            validate_sequence(seq, frame_range=frame_range)
        else:
            seq = read_mots_txt(path, frame_base=self.frame_base, name=name, frame_range=frame_range)
        self._cache[name] = seq
        return seq

    def image_size(self, name: str) -> tuple[int, int] | None:
        """``(H, W)`` from the annotations, or ``None`` when they hold no object."""
        return self.annotations(name).image_size
