"""Checks on MOTS annotations and results; each problem names the file, line and ids.

The official evaluators reject overlapping masks and duplicate ids within a frame, so segtrack
checks them at the edge, when a file is read (and again, with ``role`` in the messages, when
``segtrack eval`` scores a file), rather than deep inside training or evaluation. This module is
the one implementation of those checks; the evaluator reuses the masks they decode.

:func:`validate_sequence` runs over all objects of a sequence at once, with NumPy, on its
:class:`~segtrack.data.sequence_masks.SequenceMasks`. Masks of a frame are disjoint when their
foreground intervals, sorted, never overlap a neighbour, so the overlap check of a whole
sequence is one sort; only a frame that fails it goes through the pairwise search that names the
objects (:func:`~segtrack.data.overlaps.find_overlaps`). :func:`check_frame_base` says when a
file looks numbered from 1 but was read from 0.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Mapping, NoReturn, Sequence

import numpy as np

from segtrack.data.errors import MotsFormatError
from segtrack.data.mots_objects import MotsSequence
from segtrack.data.overlaps import find_overlaps
from segtrack.data.sequence_masks import SequenceMasks

LineNumbers = Mapping[tuple[int, int], "int | Sequence[int]"]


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


def check_frame_base(
    seq: MotsSequence,
    frame_range: tuple[int, int],
    frame_base: int,
    role: str = "annotations",
    line: int | None = None,
) -> None:
    """Say when a file read with ``frame_base`` 0 looks numbered from 1 (MOTSChallenge).

    ``seq`` is the file as read (0-based frames), ``frame_range`` its sequence's ``(first, last)``
    frames (0-based, inclusive: a seqmap entry, the image count, or what ``segtrack eval``
    scores). Read with the wrong base, every frame of a 1-based file is one too late:

    - first frame 1 and last frame one past ``last``: the file cannot be right as read; raises
      :class:`MotsFormatError` naming the file, the line of that last frame (``line``, or found
      in the file), and ``--frame-base 1``;
    - ``role`` ``"ground truth"`` or ``"annotations"`` whose first frame is 1 and last frame is
      ``last``, while the range starts at 0 or 1: fits, but it is what a 1-based file gives
      (KITTI MOTS annotates frame 0 of every sequence); prints one warning line on stderr.
      Results are not warned about: a tracker that confirms tracks after a few hits has no
      output in frame 0.

    Nothing is said for ``frame_base`` 1 or an empty file.
    """
    if frame_base != 0 or not seq.frames:
        return
    low, high = min(seq.frames), max(seq.frames)
    first, last = frame_range
    where = seq.path or seq.name
    if low == 1 and high == last + 1:
        raise MotsFormatError(
            where, line if line is not None else _first_line_of_frame(seq.path, high),
            f"{role}: frame {high} is beyond the sequence's last frame {last} ({first}..{last}) and there is no "
            "frame 0: numbered from 1 (MOTSChallenge)? pass --frame-base 1",
        )
    if role in ("ground truth", "annotations") and low == 1 and high == last and first <= 1:
        print(
            f"warning: {where}: {role} frames run 1..{last}: no frame 0 and the last is the sequence's last, as in "
            "a file numbered from 1 (MOTSChallenge); read from 0, each frame counts one late against files "
            "numbered from 0: pass --frame-base 1 if it is numbered from 1",
            file=sys.stderr,
        )


def _first_line_of_frame(path: str | None, frame: int) -> int | None:
    """Line number of the first line of ``frame`` (as written) in the file ``path``, for an error."""
    if path is None:
        return None
    token = str(frame)
    try:
        with open(path, encoding="utf-8") as handle:
            for line_no, text in enumerate(handle, start=1):
                if text.split(" ", 1)[0] == token:
                    return line_no
    except (OSError, UnicodeDecodeError):
        return None
    return None
