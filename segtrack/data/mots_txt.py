"""KITTI MOTS and MOTSChallenge text format: read and write, one object per line.

Each line is ``time_frame object_id class_id img_height img_width rle`` where ``rle`` is a COCO
compressed RLE ``counts`` string (column-major, as pycocotools writes it). KITTI MOTS numbers
frames from 0, MOTSChallenge from 1; in memory segtrack always numbers frames from 0, and
``frame_base`` says how the file numbers them.

Lines become :class:`~segtrack.data.mots_objects.MotsObject` (ids and classes as described
there; the class is always read from column 3). Reading checks the file with
:mod:`segtrack.data.validation`, which knows nothing of this format beyond line numbers.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable

from segtrack.data.errors import MotsFormatError, decode_text
from segtrack.data.mots_objects import CLASS_NAMES, MotsObject, MotsSequence
from segtrack.data.validation import check_frame_base, validate_sequence
from segtrack.utils.atomic import atomic_open

#: The columns of one line, as error messages name them.
LINE_FORMAT = "time_frame object_id class_id img_height img_width rle"


def _parse_int(token: str, column: str, path: str | os.PathLike, line_no: int) -> int:
    try:
        return int(token)
    except ValueError:
        raise MotsFormatError(path, line_no, f"{column} must be an integer, got {token!r}") from None


def parse_mots_line(text: str, path: str | os.PathLike, line_no: int, frame_base: int = 0) -> MotsObject:
    """Parse one line; errors name ``path:line_no``."""
    parts = text.split()
    if len(parts) != 6:
        raise MotsFormatError(
            path,
            line_no,
            f"expected 6 space-separated columns ({LINE_FORMAT}), got {len(parts)}",
        )
    frame = _parse_int(parts[0], "time_frame", path, line_no) - frame_base
    obj_id = _parse_int(parts[1], "object_id", path, line_no)
    class_id = _parse_int(parts[2], "class_id", path, line_no)
    height = _parse_int(parts[3], "img_height", path, line_no)
    width = _parse_int(parts[4], "img_width", path, line_no)
    if frame < 0:
        raise MotsFormatError(path, line_no, f"time_frame {parts[0]} is below the first frame ({frame_base})")
    if class_id not in CLASS_NAMES:
        raise MotsFormatError(path, line_no, f"unknown class_id {class_id}; expected 1 (car), 2 (pedestrian) or 10 (ignore)")
    if height <= 0 or width <= 0:
        raise MotsFormatError(path, line_no, f"image size must be positive, got {height}x{width}")
    return MotsObject(frame, obj_id, class_id, height, width, parts[5])


def read_mots_txt(
    path: str | os.PathLike,
    frame_base: int = 0,
    validate: bool = True,
    name: str | None = None,
    frame_range: tuple[int, int] | None = None,
) -> MotsSequence:
    """Read one ``<seq>.txt`` file.

    ``frame_base`` is 0 for KITTI MOTS, 1 for MOTSChallenge. With ``validate`` the file is checked
    by :func:`segtrack.data.validation.validate_sequence` (RLE sizes, duplicate ids, overlaps,
    constant image size, and with ``frame_range = (first, last)``, 0-based inclusive as in a
    seqmap, frames inside that range, after :func:`segtrack.data.validation.check_frame_base`)
    and the first problem raises :class:`MotsFormatError` naming ``path:line``. Bytes that are
    not UTF-8 raise it with the line and the byte offset. Blank lines are skipped; object order
    within a frame is kept.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: annotation file not found")
    objects: list[MotsObject] = []
    # (frame, id) -> its lines in file order; more than one line is a duplicate id.
    line_numbers: dict[tuple[int, int], list[int]] = {}
    try:
        with open(path, encoding="utf-8") as handle:
            for line_no, text in enumerate(handle, start=1):
                if not text.strip():
                    continue
                obj = parse_mots_line(text, path, line_no, frame_base)
                objects.append(obj)
                line_numbers.setdefault((obj.frame, obj.obj_id), []).append(line_no)
    except UnicodeDecodeError:
        # The decoder's position counts from its read buffer: decode the whole file again to
        # name the line and the byte offset (decode_text raises).
        decode_text(path.read_bytes(), path, f"ASCII text ({LINE_FORMAT} per line)")
        raise
    seq = MotsSequence.from_objects(name or path.stem, objects, path=str(path))
    if validate and frame_range is not None and seq.frames:
        last_lines = [line_numbers[(o.frame, o.obj_id)][0] for o in seq.frames[max(seq.frames)]]
        check_frame_base(seq, frame_range, frame_base, "annotations", line=min(last_lines))
    if validate:
        validate_sequence(seq, line_numbers=line_numbers, frame_range=frame_range, frame_base=frame_base)
    return seq


def format_mots_line(obj: MotsObject, frame_base: int = 0) -> str:
    return f"{obj.frame + frame_base} {obj.obj_id} {obj.class_id} {obj.height} {obj.width} {obj.rle}"


def write_mots_txt(
    path: str | os.PathLike,
    objects: MotsSequence | Iterable[MotsObject],
    frame_base: int = 0,
) -> None:
    """Write objects sorted by frame (stable within a frame), atomically."""
    items = list(objects.objects()) if isinstance(objects, MotsSequence) else list(objects)
    items.sort(key=lambda o: o.frame)
    with atomic_open(path, "w") as handle:
        for obj in items:
            handle.write(format_mots_line(obj, frame_base) + "\n")
