"""Checks on MOTS annotations and results; each problem names the file, line and ids.

The official evaluators reject overlapping masks and duplicate ids within a frame, so segtrack
checks them at the edge, when a file is read (and again, with ``role`` in the messages, when
``segtrack eval`` scores a file), rather than deep inside training or evaluation. This module is
the one implementation of those checks; the evaluator reuses what it decodes here.

Everything runs over all objects of a sequence at once, with NumPy:

- :func:`decode_rle_counts` decodes every COCO compressed RLE string of a sequence together
  (no per-character Python): run totals, a reason per bad string, and the foreground runs as
  pixel intervals. pycocotools trusts its input (a string whose runs do not add up to ``h * w``
  makes ``decode`` write past its buffer), so every string is checked before pycocotools sees it.
- :class:`SequenceMasks` is the columnar view of a sequence (frame, id, class, size per object,
  and the decoded intervals) that :func:`validate_sequence` checks and returns.
- Masks of a frame are disjoint when their foreground intervals, sorted, never overlap a
  neighbour, so the overlap check of a whole sequence is one sort; only a frame that fails it
  goes through the pairwise search that names the objects.

The scalar :func:`rle_counts_total` is the readable reference of the format (tests compare the
vectorised decoder with it).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, NoReturn, Sequence

import numpy as np
from pycocotools import mask as mask_utils

from segtrack.data.errors import MotsFormatError
from segtrack.data.mots_txt import MotsObject, MotsSequence, rle_areas

# pycocotools reads a run into a C ``int`` five bits per character, so a run of more than 7
# characters (35 bits) is beyond what it can read back; such strings are rejected. 7 characters
# hold any run of an image below 2**34 pixels.
MAX_RUN_CHARS = 7

LineNumbers = Mapping[tuple[int, int], "int | Sequence[int]"]


def rle_counts_total(counts: str) -> int:
    """Sum of the run lengths in a COCO compressed RLE string (must equal ``h * w``).

    The string holds run lengths as 5-bit groups offset by 48 (continuation bit 0x20, sign bit
    0x10 in the last group); from the fourth run on (index ``j >= 3``), each value is a delta to
    run ``j - 2``. Raises ``ValueError`` for characters outside the alphabet or a negative run.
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


@dataclass(frozen=True)
class RleDecoding:
    """``N`` COCO compressed RLE strings decoded together.

    - ``totals``: ``int64 [N]``, pixels each string covers (must equal ``h * w``); meaningless
      where ``problems[i]`` is set.
    - ``problems``: ``None`` for a well-formed string, else a short reason (non-ASCII or invalid
      character, a run cut by the end of the string, a run over :data:`MAX_RUN_CHARS`
      characters, a negative run).
    - ``fg_start``, ``fg_end``, ``fg_owner``: ``int64 [K]``, every non-empty foreground run as the
      half-open interval ``[start, end)`` of column-major pixel indices (as pycocotools counts
      them) and the index of its string; ordered by string, then position. Empty when decoded
      with ``intervals=False``; meaningless for strings with a problem.
    """

    totals: np.ndarray
    problems: list[str | None]
    fg_start: np.ndarray
    fg_end: np.ndarray
    fg_owner: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        """``bool [N]``: the string is well formed (its total still has to match ``h * w``)."""
        return np.fromiter((p is None for p in self.problems), dtype=bool, count=len(self.problems))

    def areas(self) -> np.ndarray:
        """``int64 [N]`` foreground pixels per string (from the intervals)."""
        lengths = (self.fg_end - self.fg_start).astype(np.float64)
        # Float sums of integers below 2**53 are exact.
        return np.bincount(self.fg_owner, weights=lengths, minlength=len(self.problems)).astype(np.int64)


def _empty_i64() -> np.ndarray:
    return np.zeros(0, dtype=np.int64)


def decode_rle_counts(counts: Sequence[str], intervals: bool = True) -> RleDecoding:
    """Decode ``N`` compressed RLE counts strings at once (see :class:`RleDecoding`).

    Format (pycocotools ``rleFrString``): a run is a group of characters ``c - 48`` in
    ``0..63``; the low 5 bits carry the value, least significant group first, bit 0x20 says
    another character follows, and bit 0x10 of the last character sign-extends the value. Runs
    ``0, 1, 2`` are stored as they are; from run 3 on the stored value is a delta to run ``j - 2``.
    Runs alternate background, foreground, starting with background.
    """
    n = len(counts)
    problems: list[str | None] = [None] * n
    if n == 0:
        e = _empty_i64()
        return RleDecoding(e, problems, e, e.copy(), e.copy())
    strings = list(counts)
    try:
        raw = "".join(strings).encode("ascii")
    except UnicodeEncodeError:
        for i, s in enumerate(strings):
            if not s.isascii():
                problems[i] = "RLE string has a non-ASCII character"
                strings[i] = ""
        raw = "".join(strings).encode("ascii")
    lengths = np.fromiter(map(len, strings), dtype=np.int64, count=n)
    cum_len = np.cumsum(lengths)
    nonempty = lengths > 0
    last_char = cum_len[nonempty] - 1
    # uint8 arithmetic wraps characters below '0' to values above 63.
    chars = np.frombuffer(raw, dtype=np.uint8) - np.uint8(48)

    invalid = np.flatnonzero(chars > 63)
    if invalid.size:
        string_start = cum_len - lengths
        for i in np.unique(np.searchsorted(cum_len, invalid, side="right")).tolist():
            if problems[i] is None:
                first_bad = int(invalid[np.searchsorted(invalid, string_start[i])] - string_start[i])
                problems[i] = f"RLE string has an invalid character {strings[i][first_bad]!r} (expected '0'..'o')"
        chars = chars.copy()
        chars[invalid] = 0  # a one-character run: keeps the rest of the string decodable

    # A run ends at a character without the continuation bit (value < 32 in 0..63).
    ends = chars < 32
    dangling = np.flatnonzero(nonempty)[~ends[last_char]]
    for i in dangling.tolist():
        if problems[i] is None:
            problems[i] = "RLE string ends inside a run"
    # Close dangling runs at the string boundary so that no run spans two strings.
    ends[last_char] = True
    run_last = np.flatnonzero(ends)  # last character of each run
    num_runs = run_last.size
    if num_runs == 0:  # only empty strings
        e = _empty_i64()
        return RleDecoding(np.zeros(n, dtype=np.int64), problems, e, e.copy(), e.copy())
    # Runs per string, and the index of each string's first run.
    runs_before_end = np.searchsorted(run_last, cum_len, side="left")
    runs_per_string = np.diff(runs_before_end, prepend=0)
    first_run = runs_before_end - runs_per_string

    # The last character's 5 bits, sign-extended (bit 0x10), are the run's most significant group.
    values = ((chars[run_last] ^ np.uint8(0x10)).view(np.int8) - np.int8(0x10)).astype(np.int64)
    # Lower groups, Horner-style from the top, only for the (few) runs that have them: a run's
    # characters before its last are continuation characters, the nearest first.
    continuation = np.flatnonzero(~ends)
    pos = continuation[ends[continuation + 1]]  # the character just before a run's last
    ends_multi = np.zeros(chars.size, dtype=bool)
    ends_multi[pos + 1] = True
    multi = np.flatnonzero(ends_multi[run_last])  # index of that run (pos is sorted, so is this)
    for _ in range(1, MAX_RUN_CHARS):
        if multi.size == 0:
            break
        values[multi] = (values[multi] << 5) | (chars[pos] & np.uint8(0x1F)).astype(np.int64)
        prev = pos - 1
        more = prev >= 0
        more[more] = ~ends[prev[more]]
        multi, pos = multi[more], prev[more]
    too_long = multi  # runs with a character left after MAX_RUN_CHARS

    # Undo the deltas: run g = value g + run g - 2 from the fourth run of its string on. Runs
    # two apart share the parity of their global index, so each parity is a cumulative sum that
    # restarts at the first three runs of every string (global runs 0 and 1 always restart).
    restart = np.sort(np.concatenate([first_run[runs_per_string > k] + k for k in range(3)]))
    runs = np.empty(num_runs, dtype=np.int64)
    for parity in (0, 1):
        sums = np.cumsum(values[parity::2])
        seg = (restart[(restart & 1) == parity] - parity) // 2
        if seg.size == 0:
            continue
        offsets = np.where(seg > 0, sums[np.maximum(seg - 1, 0)], 0)
        sums -= np.repeat(offsets, np.diff(seg, append=sums.size))
        runs[parity::2] = sums

    negative = np.flatnonzero(runs < 0)
    for label, bad_runs in (
        (f"RLE string holds a run of more than {MAX_RUN_CHARS} characters (beyond what pycocotools reads)", too_long),
        ("RLE string decodes to a negative run length", negative),
    ):
        if bad_runs.size:
            for i in np.unique(np.searchsorted(runs_before_end, bad_runs, side="right")).tolist():
                if problems[i] is None:
                    problems[i] = label

    # Pixel position after each run, within its string.
    ends_cum = np.cumsum(runs)
    before = np.where(first_run > 0, ends_cum[np.maximum(first_run - 1, 0)], 0)
    totals = np.zeros(n, dtype=np.int64)
    has_runs = runs_per_string > 0
    totals[has_runs] = ends_cum[runs_before_end[has_runs] - 1] - before[has_runs]
    if not intervals:
        e = _empty_i64()
        return RleDecoding(totals, problems, e, e.copy(), e.copy())

    # Foreground runs have an odd index within their string: global parity differs from the
    # parity of the string's first run.
    odd_global = np.zeros(num_runs, dtype=bool)
    odd_global[1::2] = True
    fg = np.flatnonzero((odd_global ^ np.repeat((first_run & 1).astype(bool), runs_per_string)) & (runs > 0))
    owner = np.searchsorted(runs_before_end, fg, side="right")
    fg_end = ends_cum[fg] - before[owner]
    return RleDecoding(totals, problems, fg_end - runs[fg], fg_end, owner)


def rle_counts_totals(counts: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Run totals of many strings at once: ``(totals int64[N], ok bool[N])``.

    Where ``ok`` is False the string is malformed (see :func:`decode_rle_counts` for the
    reasons) and ``totals`` is meaningless there.
    """
    decoded = decode_rle_counts(counts, intervals=False)
    return decoded.totals, decoded.ok


@dataclass
class SequenceMasks:
    """Columnar view of a sequence's objects: frame order, file order within a frame.

    ``frame``, ``obj_id``, ``class_id``, ``height``, ``width`` are ``int64 [N]`` (0-based frames);
    ``objects[i]`` is object ``i``; ``rle`` holds the decoded strings (with intervals). Built by
    :meth:`from_sequence`; :func:`validate_sequence` checks and returns it, and the evaluator
    reads the intervals from it instead of decoding again.
    """

    seq: MotsSequence
    objects: list[MotsObject]
    frame: np.ndarray
    obj_id: np.ndarray
    class_id: np.ndarray
    height: np.ndarray
    width: np.ndarray
    rle: RleDecoding
    # Computed on first use (the overlap check, then matching, read the same arrays).
    _sorted: tuple[np.ndarray, np.ndarray, np.ndarray] | None = field(default=None, init=False, repr=False)
    _areas: np.ndarray | None = field(default=None, init=False, repr=False)

    @classmethod
    def from_sequence(cls, seq: MotsSequence) -> "SequenceMasks":
        objects = list(seq.objects())
        n = len(objects)

        def column(name: str) -> np.ndarray:
            return np.fromiter((getattr(o, name) for o in objects), dtype=np.int64, count=n)

        return cls(
            seq=seq,
            objects=objects,
            frame=column("frame"),
            obj_id=column("obj_id"),
            class_id=column("class_id"),
            height=column("height"),
            width=column("width"),
            rle=decode_rle_counts([o.rle for o in objects]),
        )

    def __len__(self) -> int:
        return len(self.objects)

    @property
    def image_size(self) -> tuple[int, int] | None:
        """``(height, width)`` of the first object, or ``None`` for an empty sequence."""
        if not self.objects:
            return None
        return int(self.height[0]), int(self.width[0])

    def areas(self) -> np.ndarray:
        """``int64 [N]`` mask areas in pixels."""
        if self._areas is None:
            self._areas = self.rle.areas()
        return self._areas

    def sorted_intervals(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Foreground intervals of all objects on one axis, sorted: ``(start, end, owner)``.

        A pixel of frame ``f`` at column-major index ``p`` sits at ``f * H * W + p``, so
        intervals of different frames never meet. Needs one image size (checked by
        :func:`validate_sequence`). ``int64 [K]`` each; ``owner`` indexes :attr:`objects`.
        """
        if self._sorted is None:
            r = self.rle
            if r.fg_owner.size == 0:
                self._sorted = (_empty_i64(), _empty_i64(), _empty_i64())
            else:
                pixels = self.height[0] * self.width[0]
                offset = self.frame[r.fg_owner] * pixels
                start = r.fg_start + offset
                # Each object's intervals are sorted and objects come frame by frame, so the
                # array is a few sorted runs per frame: a stable (merge) sort is near linear.
                order = np.argsort(start, kind="stable")
                self._sorted = (start[order], (r.fg_end + offset)[order], r.fg_owner[order])
        return self._sorted


def find_overlaps(objects: list[MotsObject]) -> list[tuple[int, int]]:
    """Pairs of object ids whose masks share at least one pixel (empty list if disjoint).

    The RLE strings must be well formed (pycocotools reads them).
    """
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


class _Lines:
    """Line numbers for messages: from ``line_numbers``, else found in the file on demand."""

    def __init__(self, seq: MotsSequence, line_numbers: LineNumbers | None, frame_base: int) -> None:
        self.seq, self.given, self.frame_base = seq, line_numbers, frame_base
        self._scanned: dict[tuple[int, int], list[int]] | None = None

    def __call__(self, frame: int, obj_id: int, occurrence: int = 0) -> int | None:
        """Line of the ``occurrence``-th object ``(frame, obj_id)`` (0-based frame)."""
        if self.given is not None:
            value = self.given.get((frame, obj_id))
        else:
            value = self._scan().get((frame, obj_id))
        if value is None:
            return None
        if isinstance(value, int):
            return value
        return value[min(occurrence, len(value) - 1)] if len(value) else None

    def _scan(self) -> dict[tuple[int, int], list[int]]:
        # Only reached while reporting an error, for sequences read without line numbers.
        if self._scanned is None:
            self._scanned = {}
            path = self.seq.path
            if path and Path(path).is_file():
                with open(path, encoding="utf-8", errors="replace") as handle:
                    for line_no, text in enumerate(handle, start=1):
                        parts = text.split(maxsplit=2)
                        try:
                            key = (int(parts[0]) - self.frame_base, int(parts[1]))
                        except (IndexError, ValueError):
                            continue
                        self._scanned.setdefault(key, []).append(line_no)
        return self._scanned


def validate_sequence(
    seq: MotsSequence,
    line_numbers: LineNumbers | None = None,
    num_frames: int | None = None,
    check_overlaps: bool = True,
    frame_range: tuple[int, int] | None = None,
    *,
    role: str | None = None,
    frame_base: int = 0,
    image_size: tuple[int, int] | None = None,
    masks: SequenceMasks | None = None,
) -> SequenceMasks:
    """Raise :class:`MotsFormatError` for the first problem found in ``seq``; return its masks.

    Checks, per object in frame order (file order within a frame): with ``frame_range = (first,
    last)`` (inclusive, 0-based, e.g. a seqmap entry) no frame outside it; with ``num_frames`` no
    frame at or beyond it; one image size for the whole sequence, equal to ``image_size`` when
    given (the ground truth's, when checking results); no duplicate object id in a frame; RLE
    strings well formed and covering the line's ``height * width``. Then, with
    ``check_overlaps``, no overlapping masks in a frame (ignore regions included).

    Messages: ``role`` (e.g. ``"results"``) starts them; frames are printed in the file's
    numbering (``frame + frame_base``). ``line_numbers`` maps ``(frame, obj_id)`` to the line of
    that object, or to the list of its lines in file order when it repeats (a duplicate is
    reported at its second line); without it the line is looked up in ``seq.path`` when there is
    a problem to report.

    Returns the :class:`SequenceMasks` that was checked (``masks`` when given), for reuse.
    """
    masks = SequenceMasks.from_sequence(seq) if masks is None else masks
    n = len(masks)
    if n == 0:
        return masks
    path = seq.path
    lines = _Lines(seq, line_numbers, frame_base)
    prefix = f"{role}: " if role else ""

    def fail(line: int | None, message: str) -> NoReturn:
        raise MotsFormatError(path, line, prefix + message)

    frame, ids = masks.frame, masks.obj_id
    height, width = masks.height, masks.width
    fb = frame_base

    outside = np.zeros(n, dtype=bool)
    if frame_range is not None:
        outside = (frame < frame_range[0]) | (frame > frame_range[1])
    beyond = np.zeros(n, dtype=bool)
    if num_frames is not None:
        # Frames read from files are never negative; in-memory sequences may be.
        beyond = (frame >= num_frames) | (frame < 0)
    expected = image_size if image_size is not None else (int(height[0]), int(width[0]))
    wrong_size = (height != expected[0]) | (width != expected[1])
    # Repeated (frame, id): a stable sort keeps file order, so every later occurrence is flagged.
    order = np.lexsort((ids, frame))
    same = (frame[order][1:] == frame[order][:-1]) & (ids[order][1:] == ids[order][:-1])
    duplicate = np.zeros(n, dtype=bool)
    duplicate[order[1:][same]] = True
    rle = masks.rle
    bad_rle = ~rle.ok | (rle.totals != height * width)
    problem = outside | beyond | wrong_size | duplicate | bad_rle
    if problem.any():
        i = int(np.argmax(problem))
        obj = masks.objects[i]
        here = f"frame {obj.frame + fb}"
        if outside[i] and frame_range is not None:
            first_frame, last_frame = frame_range[0] + fb, frame_range[1] + fb
            fail(lines(obj.frame, obj.obj_id), f"{here} is outside the sequence's frames {first_frame}..{last_frame}")
        if beyond[i] and num_frames is not None:
            where = "before the first" if obj.frame < 0 else "beyond the last"
            fail(
                lines(obj.frame, obj.obj_id),
                f"{here} is {where} of the sequence's {num_frames} frames ({fb}..{num_frames - 1 + fb})",
            )
        earlier = int(np.count_nonzero((frame[:i] == obj.frame) & (ids[:i] == obj.obj_id)))
        line = lines(obj.frame, obj.obj_id, earlier)
        if wrong_size[i]:
            if image_size is not None:
                fail(line, f"{here} object {obj.obj_id}: image size {obj.height}x{obj.width} differs from "
                           f"{expected[0]}x{expected[1]}, the ground truth's image size")
            first = masks.objects[0]
            fail(line, f"{here} object {obj.obj_id}: image size {obj.height}x{obj.width} differs from "
                       f"{expected[0]}x{expected[1]} (line {lines(first.frame, first.obj_id)}); the image size "
                       f"must not change within a sequence")
        if duplicate[i]:
            in_frame = frame == obj.frame
            frame_ids = ids[in_frame]
            uniq, counts = np.unique(frame_ids, return_counts=True)
            repeated = ", ".join(str(x) for x in uniq[counts > 1].tolist())
            first_line = lines(obj.frame, obj.obj_id, 0)
            where = f" (first at line {first_line})" if first_line is not None and first_line != line else ""
            fail(line, f"{here}: object id {obj.obj_id} appears twice{where}; object id(s) {repeated} repeat "
                       f"in this frame, but ids must be unique within a frame")
        reason = rle.problems[i] or (
            f"RLE covers {int(rle.totals[i])} pixels but the line says {obj.height}x{obj.width} = {obj.height * obj.width}"
        )
        fail(line, f"{here} object {obj.obj_id}: {reason}")

    if check_overlaps:
        start, end, owner = masks.sorted_intervals()
        # Sorted by start, disjoint intervals never start before the previous one ends; the
        # first overlap in sorted order always involves neighbours.
        clash = np.flatnonzero(start[1:] < end[:-1])
        if clash.size:
            bad_frame = int(frame[owner[clash[0]]])
            objects = [o for o, f in zip(masks.objects, frame.tolist()) if f == bad_frame]
            pairs = find_overlaps(objects)
            listed = "; ".join(f"{a} and {b}" for a, b in pairs[:5])
            more = f" (and {len(pairs) - 5} more pairs)" if len(pairs) > 5 else ""
            fail(
                lines(bad_frame, pairs[0][1]) if pairs else None,
                f"frame {bad_frame + fb}: masks of objects {listed}{more} overlap; masks in a frame must be disjoint",
            )
    return masks


def check_rle(obj: MotsObject, path: str | None, line: int | None) -> None:
    """Raise :class:`MotsFormatError` unless ``obj.rle`` is well formed and covers ``h * w``."""
    decoded = decode_rle_counts([obj.rle], intervals=False)
    reason = decoded.problems[0]
    if reason is None and int(decoded.totals[0]) != obj.height * obj.width:
        reason = f"RLE covers {int(decoded.totals[0])} pixels but the line says {obj.height}x{obj.width} = {obj.height * obj.width}"
    if reason is not None:
        raise MotsFormatError(path, line, f"frame {obj.frame} object {obj.obj_id}: {reason}")
