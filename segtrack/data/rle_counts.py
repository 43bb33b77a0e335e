"""COCO compressed RLE counts strings, decoded and checked in NumPy.

pycocotools trusts its input (a string whose runs do not add up to ``h * w`` makes ``decode``
write past its buffer), so every string read from a file goes through :func:`decode_rle_counts`
before pycocotools sees it. It decodes all strings of a sequence together (no per-character
Python): run totals, a reason per bad string, and the foreground runs as pixel intervals.

The scalar :func:`rle_counts_total` is the readable reference of the format (tests compare the
vectorised decoder with it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

# pycocotools reads a run into a C ``int`` five bits per character, so a run of more than 7
# characters (35 bits) is beyond what it can read back; such strings are rejected. 7 characters
# hold any run of an image below 2**34 pixels.
MAX_RUN_CHARS = 7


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
