"""Checks on MOTS annotations and results; each problem names the file, line and ids.

The official evaluators reject overlapping masks and duplicate ids within a frame, so segtrack
checks them at the edge, when a file is read, rather than deep inside training or evaluation.

The RLE size check runs over every object of a file at once (:func:`rle_counts_totals`, NumPy);
the scalar :func:`rle_counts_total` is the reference and produces the messages.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
from pycocotools import mask as mask_utils

from segtrack.data.errors import MotsFormatError
from segtrack.data.mots_txt import MotsObject, MotsSequence, rle_areas

# A run of the COCO compressed alphabet holds 5 bits per character; 7 characters (35 bits) hold
# any run of any real image. Longer runs are legal but rare, and sending them to the scalar path
# keeps the vectorised sums far from int64 overflow.
_MAX_FAST_RUN_CHARS = 7

LineNumbers = Mapping[tuple[int, int], "int | Sequence[int]"]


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


def rle_counts_totals(counts: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised :func:`rle_counts_total` over many strings.

    Returns ``(totals int64[N], ok bool[N])``. Where ``ok`` is False the string is malformed or
    unusual (bad character, unfinished run, negative run, a run over 7 characters) and
    ``totals`` is meaningless there: call :func:`rle_counts_total` on it for the exact answer.
    """
    n = len(counts)
    totals = np.zeros(n, dtype=np.int64)
    ok = np.ones(n, dtype=bool)
    if n == 0:
        return totals, ok
    lens = np.fromiter((len(s) for s in counts), dtype=np.int64, count=n)
    try:
        raw = "".join(counts).encode("ascii")
    except UnicodeEncodeError:
        # Rare: let the scalar path find which strings are bad.
        for i, s in enumerate(counts):
            if not s.isascii():
                ok[i] = False
        good = np.flatnonzero(ok)
        sub_totals, sub_ok = rle_counts_totals([counts[i] for i in good])
        totals[good], ok[good] = sub_totals, sub_ok
        return totals, ok
    if not raw:
        return totals, ok
    # Character-level work stays in uint8 (12 M characters for all of KITTI MOTS).
    c = np.frombuffer(raw, dtype=np.uint8) - np.uint8(48)  # below 48 wraps to > 63
    cum_lens = np.cumsum(lens)

    def string_of(char_index: np.ndarray) -> np.ndarray:
        return np.searchsorted(cum_lens, char_index, side="right")

    bad_char = np.flatnonzero(c > 63)
    ok[string_of(bad_char)] = False
    ends = c < 32  # no continuation bit (0x20) for characters of the alphabet
    nonempty = lens > 0
    # A string whose last character continues a run is unfinished (and would bleed into the next).
    ok[nonempty & ~ends[np.maximum(cum_lens - 1, 0)]] = False
    end_idx = np.flatnonzero(ends)
    if end_idx.size == 0:
        return totals, ok
    starts = np.empty_like(end_idx)
    starts[0] = 0
    starts[1:] = end_idx[:-1] + 1
    lengths = end_idx - starts + 1
    str_of_group = string_of(end_idx)
    ok[str_of_group[lengths > _MAX_FAST_RUN_CHARS]] = False
    # A run that starts in an unfinished string ends in the next one: that one is corrupt too.
    ok[str_of_group[string_of(starts) != str_of_group]] = False
    # Most runs are one character; add the higher 5-bit groups only where a run has them.
    low = c & np.uint8(0x1F)
    values = low[starts].astype(np.int64)
    longer = np.flatnonzero(lengths > 1)
    for j in range(1, _MAX_FAST_RUN_CHARS):
        if longer.size == 0:
            break
        values[longer] += low[starts[longer] + j].astype(np.int64) << (5 * j)
        longer = longer[lengths[longer] > j + 1]
    negative = np.flatnonzero(c[end_idx] & np.uint8(0x10))
    values[negative] -= np.int64(1) << (5 * np.minimum(lengths[negative], _MAX_FAST_RUN_CHARS))
    # Index of each run within its string; from index 3 on a run is a delta to the run two back,
    # so each parity class is a segmented cumulative sum starting at run 1 (odd) or run 2 (even).
    first_group = np.searchsorted(str_of_group, np.arange(n))
    r = np.arange(values.size) - first_group[str_of_group]
    runs = values.copy()
    for parity, base_r in ((1, 1), (0, 2)):
        chain = (r >= 3) & (r % 2 == parity)
        if not chain.any():
            continue
        cs = np.cumsum(np.where(chain, values, 0))
        before = np.where(first_group > 0, cs[np.maximum(first_group - 1, 0)], 0)
        base_idx = np.minimum(first_group + base_r, values.size - 1)
        sel = np.flatnonzero(chain)
        s = str_of_group[sel]
        runs[sel] = values[base_idx[s]] + cs[sel] - before[s]
    ok[str_of_group[runs < 0]] = False
    has_groups = np.bincount(str_of_group, minlength=n) > 0
    group_sums = np.add.reduceat(runs, first_group[has_groups])
    totals[has_groups] = group_sums
    return totals, ok


def _rle_error(obj: MotsObject, total: int | None, error: str | None) -> str | None:
    if error is not None:
        return f"frame {obj.frame} object {obj.obj_id}: {error}"
    if total != obj.height * obj.width:
        return (
            f"frame {obj.frame} object {obj.obj_id}: RLE covers {total} pixels but the line says "
            f"{obj.height}x{obj.width} = {obj.height * obj.width}"
        )
    return None


def check_rle(obj: MotsObject, path: str | None, line: int | None) -> None:
    """Raise :class:`MotsFormatError` unless ``obj.rle`` is well formed and covers ``h * w``."""
    try:
        total, error = rle_counts_total(obj.rle), None
    except ValueError as err:
        total, error = None, str(err)
    message = _rle_error(obj, total, error)
    if message is not None:
        raise MotsFormatError(path, line, message)


def find_overlaps(objects: list[MotsObject]) -> list[tuple[int, int]]:
    """Pairs of object ids whose masks share at least one pixel (empty list if disjoint)."""
    if len(objects) < 2:
        return []
    rles = [o.rle_dict for o in objects]
    # Disjoint masks: area of the union equals the summed areas (one C call, no decoding).
    union = mask_utils.merge(rles, intersect=False)
    if int(mask_utils.area(union)) == int(rle_areas(rles).sum()):
        return []
    ious = mask_utils.iou(rles, rles, [0] * len(rles))
    pairs: list[tuple[int, int]] = []
    for i in range(len(objects)):
        for j in range(i + 1, len(objects)):
            if ious[i, j] > 0:
                pairs.append((objects[i].obj_id, objects[j].obj_id))
    return pairs


def _line_of(lines: LineNumbers, frame: int, obj_id: int, occurrence: int) -> int | None:
    """Line of the ``occurrence``-th object ``(frame, obj_id)``; values may be one line or a list."""
    value = lines.get((frame, obj_id))
    if value is None:
        return None
    if isinstance(value, int):
        return value
    return value[min(occurrence, len(value) - 1)] if len(value) else None


def validate_sequence(
    seq: MotsSequence,
    line_numbers: LineNumbers | None = None,
    num_frames: int | None = None,
    check_overlaps: bool = True,
    frame_range: tuple[int, int] | None = None,
) -> None:
    """Raise :class:`MotsFormatError` for the first problem found in ``seq``.

    Checks: RLE size agrees with the line's height/width; one image size for the whole sequence;
    no duplicate object id in a frame; no overlapping masks in a frame (ignore region included);
    with ``num_frames``, no frame at or beyond it; with ``frame_range = (first, last)``
    (inclusive, 0-based, e.g. a seqmap entry), no frame outside it. ``line_numbers`` maps
    ``(frame, obj_id)`` to the line of that object, or to the list of its lines in file order
    when it repeats (so a duplicate is reported at its second line), for messages.
    """
    path = seq.path
    lines: LineNumbers = line_numbers or {}
    if frame_range is None and num_frames is not None:
        frame_range = (0, num_frames - 1)
    all_objects = list(seq.objects())
    totals, fast_ok = rle_counts_totals([o.rle for o in all_objects])
    index = 0
    size: tuple[int, int] | None = None
    size_line: int | None = None
    for frame in sorted(seq.frames):
        objects = seq.frames[frame]
        seen: dict[int, int] = {}
        for obj in objects:
            occurrence = seen.get(obj.obj_id, 0)
            line = _line_of(lines, obj.frame, obj.obj_id, occurrence)
            if frame_range is not None and not frame_range[0] <= obj.frame <= frame_range[1]:
                raise MotsFormatError(
                    path,
                    line,
                    f"frame {obj.frame} is outside the sequence's frames {frame_range[0]}..{frame_range[1]}",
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
            if occurrence:
                first_line = _line_of(lines, obj.frame, obj.obj_id, 0)
                where = f" (first at line {first_line})" if first_line is not None and first_line != line else ""
                raise MotsFormatError(path, line, f"frame {frame}: object id {obj.obj_id} appears twice{where}")
            seen[obj.obj_id] = occurrence + 1
            if fast_ok[index]:
                message = _rle_error(obj, int(totals[index]), None)
                if message is not None:
                    raise MotsFormatError(path, line, message)
            else:
                check_rle(obj, path, line)
            index += 1
        if check_overlaps:
            pairs = find_overlaps(objects)
            if pairs:
                a, b = pairs[0]
                raise MotsFormatError(
                    path,
                    _line_of(lines, frame, b, 0),
                    f"frame {frame}: masks of objects {a} and {b} overlap; masks in a frame must be disjoint",
                )
