"""Checks on MOTS annotations and results; each problem names the file, line and ids.

The official evaluators reject overlapping masks and duplicate ids within a frame, so segtrack
checks them at the edge, when a file is read, rather than deep inside training or evaluation.
"""

from __future__ import annotations

from pycocotools import mask as mask_utils

from segtrack.data.errors import MotsFormatError
from segtrack.data.mots_txt import MotsObject, MotsSequence


def rle_counts_total(counts: str) -> int:
    """Sum of the run lengths in a COCO compressed RLE string (must equal ``h * w``).

    The string holds run lengths as 5-bit groups offset by 48 (continuation bit 0x20, sign bit
    0x10 in the last group); from the third run on, each value is a delta to the run two back.
    Raises ``ValueError`` for characters outside the alphabet or a negative run.
    """
    runs: list[int] = []
    pos, n = 0, len(counts)
    while pos < n:
        value, shift, more = 0, 0, True
        while more:
            if pos >= n:
                raise ValueError("RLE string ends inside a run")
            c = ord(counts[pos]) - 48
            if c < 0 or c > 63:
                raise ValueError(f"RLE string has an invalid character {counts[pos]!r}")
            value |= (c & 0x1F) << (5 * shift)
            more = bool(c & 0x20)
            pos += 1
            shift += 1
            if not more and (c & 0x10):
                value |= -1 << (5 * shift)
        if len(runs) > 2:
            value += runs[-2]
        if value < 0:
            raise ValueError("RLE string decodes to a negative run length")
        runs.append(value)
    return sum(runs)


def check_rle(obj: MotsObject, path: str | None, line: int | None) -> None:
    try:
        total = rle_counts_total(obj.rle)
    except ValueError as err:
        raise MotsFormatError(path, line, f"frame {obj.frame} object {obj.obj_id}: {err}") from None
    if total != obj.height * obj.width:
        raise MotsFormatError(
            path,
            line,
            f"frame {obj.frame} object {obj.obj_id}: RLE covers {total} pixels but the line says "
            f"{obj.height}x{obj.width} = {obj.height * obj.width}",
        )


def find_overlaps(objects: list[MotsObject]) -> list[tuple[int, int]]:
    """Pairs of object ids whose masks share at least one pixel (empty list if disjoint)."""
    if len(objects) < 2:
        return []
    rles = [o.rle_dict for o in objects]
    union = mask_utils.merge(rles, intersect=False)
    if int(mask_utils.area(union)) == int(mask_utils.area(rles).sum()):
        return []
    ious = mask_utils.iou(rles, rles, [0] * len(rles))
    pairs: list[tuple[int, int]] = []
    for i in range(len(objects)):
        for j in range(i + 1, len(objects)):
            if ious[i, j] > 0:
                pairs.append((objects[i].obj_id, objects[j].obj_id))
    return pairs


def validate_sequence(
    seq: MotsSequence,
    line_numbers: dict[tuple[int, int], int] | None = None,
    num_frames: int | None = None,
    check_overlaps: bool = True,
) -> None:
    """Raise :class:`MotsFormatError` for the first problem found in ``seq``.

    Checks: RLE size agrees with the line's height/width; one image size for the whole sequence;
    no duplicate object id in a frame; no overlapping masks in a frame (ignore region included);
    with ``num_frames``, no frame at or beyond it. ``line_numbers`` maps ``(frame, obj_id)`` to
    the first line of that object, for messages.
    """
    path = seq.path
    lines = line_numbers or {}
    size: tuple[int, int] | None = None
    size_line: int | None = None
    for frame, objects in seq.frames.items():
        seen: dict[int, MotsObject] = {}
        for obj in objects:
            line = lines.get((obj.frame, obj.obj_id))
            if num_frames is not None and not 0 <= obj.frame < num_frames:
                raise MotsFormatError(
                    path, line, f"frame {obj.frame} is outside the sequence's frames 0..{num_frames - 1}"
                )
            if size is None:
                size, size_line = (obj.height, obj.width), line
            elif (obj.height, obj.width) != size:
                raise MotsFormatError(
                    path,
                    line,
                    f"image size {obj.height}x{obj.width} differs from {size[0]}x{size[1]} "
                    f"(line {size_line}); the image size must not change within a sequence",
                )
            if obj.obj_id in seen:
                raise MotsFormatError(path, line, f"frame {frame}: object id {obj.obj_id} appears twice")
            seen[obj.obj_id] = obj
            check_rle(obj, path, line)
        if check_overlaps:
            pairs = find_overlaps(objects)
            if pairs:
                a, b = pairs[0]
                raise MotsFormatError(
                    path,
                    lines.get((frame, b)),
                    f"frame {frame}: masks of objects {a} and {b} overlap; masks in a frame must be disjoint",
                )
