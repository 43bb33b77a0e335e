"""Vectorised checks of COCO compressed RLE strings (many at once, no per-character Python).

pycocotools trusts its input: a counts string whose runs do not add up to ``h * w`` makes
``decode`` write past its buffer and ``iou`` return garbage. The evaluator therefore checks every
string before pycocotools sees it. :func:`segtrack.data.validation.rle_counts_total` does the
same check one character at a time in Python (about 1 s for the KITTI MOTS val split); this module
decodes all strings of a sequence together with NumPy (a few milliseconds).

Format (pycocotools ``rleFrString``): each run length is a group of characters ``c - 48`` in
``0..63``; the low 5 bits carry the value (least significant group first), bit ``0x20`` says
another character follows, and bit ``0x10`` of the last character sign-extends the value. The
first three runs are stored as they are; from the fourth run on (index ``j >= 3``) the stored value
is a delta to run ``j - 2``.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

# Runs fit in 32 bits (pycocotools stores them as uint), i.e. at most 7 groups of 5 bits.
_MAX_GROUPS = 7


def rle_totals(counts: Sequence[str]) -> tuple[np.ndarray, list[str | None]]:
    """Sum of run lengths of each counts string.

    Args:
        counts: ``N`` compressed RLE counts strings.

    Returns:
        ``(totals, problems)``: ``totals`` is ``int64 [N]`` (the pixels each string covers, which
        must equal ``h * w``; meaningless where ``problems[i]`` is set), ``problems`` holds ``None``
        for a well-formed string and a short reason otherwise (invalid character, a run split by
        the end of the string, a run too long, a negative run).
    """
    n = len(counts)
    problems: list[str | None] = [None] * n
    if n == 0:
        return np.zeros(0, dtype=np.int64), problems
    if not all(s.isascii() for s in counts):
        counts = list(counts)
        for i, s in enumerate(counts):
            if not s.isascii():
                problems[i] = "RLE string has a non-ASCII character"
                counts[i] = ""
    lengths = np.fromiter((len(s) for s in counts), dtype=np.int64, count=n)
    raw = np.frombuffer("".join(counts).encode("ascii"), dtype=np.uint8)
    string_ends = np.cumsum(lengths) - 1  # index of each string's last character
    nonempty = lengths > 0

    invalid = (raw < 48) | (raw > 111)
    if invalid.any():
        for i in np.unique(np.searchsorted(string_ends, np.flatnonzero(invalid))):
            problems[i] = "RLE string has a character outside '0'..'o'"
        raw = np.where(invalid, np.uint8(48), raw)
    chars = raw - np.uint8(48)

    # A run ends at a character without the continuation bit 0x20; the last character of every
    # string must end one (pycocotools would read past the string otherwise).
    ends = (chars & 0x20) == 0
    dangling = np.zeros(n, dtype=bool)
    dangling[nonempty] = ~ends[string_ends[nonempty]]
    for i in np.flatnonzero(dangling):
        if problems[i] is None:
            problems[i] = "RLE string ends inside a run"
    # Close dangling runs at the string boundary so that no run spans two strings.
    ends[string_ends[nonempty]] = True

    last_char = np.flatnonzero(ends)
    num_runs_total = last_char.size
    run_start = np.empty(num_runs_total, dtype=np.int64)
    run_start[:1] = 0
    run_start[1:] = last_char[:-1] + 1
    run_chars = last_char - run_start + 1
    too_long_runs = run_chars > _MAX_GROUPS
    # Add the 5-bit groups position by position; most runs have one or two characters, so the
    # later passes touch few runs.
    values = (chars[run_start] & 0x1F).astype(np.int64)
    active = np.flatnonzero(run_chars > 1)
    for k in range(1, _MAX_GROUPS):
        if active.size == 0:
            break
        values[active] |= (chars[run_start[active] + k] & 0x1F).astype(np.int64) << (5 * k)
        active = active[run_chars[active] > k + 1]
    negative = np.flatnonzero((chars[last_char] & 0x10) != 0)
    values[negative] |= np.left_shift(np.int64(-1), 5 * np.minimum(run_chars[negative], _MAX_GROUPS))

    # Run j of its string: from j >= 3 on a delta to run j - 2, so runs 1, 3, 5, ... and runs
    # 2, 4, 6, ... are each a cumulative sum within their string (run 0 stands alone).
    runs_per_string = np.zeros(n, dtype=np.int64)
    runs_per_string[nonempty] = np.diff(np.concatenate(([0], np.cumsum(ends)[string_ends[nonempty]])))
    first_run = np.cumsum(runs_per_string) - runs_per_string
    string_of_run = np.repeat(np.arange(n), runs_per_string)
    j = np.arange(num_runs_total) - first_run[string_of_run]
    runs = values.copy()
    for parity_start in (1, 2):
        # Members of this chain per string: j in parity_start, parity_start + 2, ... < R.
        members = np.maximum(runs_per_string - parity_start + 1, 0) // 2
        sel = np.flatnonzero((j >= parity_start) & ((j & 1) == (parity_start & 1)))
        if sel.size == 0:
            continue
        cums = np.cumsum(values[sel])
        offsets = np.concatenate(([0], cums))[np.cumsum(members) - members]
        runs[sel] = cums - np.repeat(offsets, members)

    for i in np.unique(string_of_run[too_long_runs]):
        if problems[i] is None:
            problems[i] = "RLE string holds a run longer than 32 bits"
    for i in np.unique(string_of_run[runs < 0]):
        if problems[i] is None:
            problems[i] = "RLE string decodes to a negative run length"
    totals = np.bincount(string_of_run, weights=runs.astype(np.float64), minlength=n)
    return np.rint(totals).astype(np.int64), problems
