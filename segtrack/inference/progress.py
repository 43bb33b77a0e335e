"""A small progress display on stderr: frames done, frames per second and ETA.

On a terminal the line is redrawn in place (carriage return); elsewhere (CI logs, files) a full
line is printed at most every ``log_interval`` seconds so logs stay short. ``message`` prints a
line (a warning) without garbling the progress line.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


def format_duration(seconds: float) -> str:
    """``H:MM:SS`` (``--:--:--`` when unknown)."""
    if seconds != seconds or seconds < 0 or seconds == float("inf"):
        return "--:--:--"
    s = int(round(seconds))
    return f"{s // 3600}:{(s // 60) % 60:02d}:{s % 60:02d}"


class Progress:
    """Progress of one sequence. ``total`` may be ``None`` (unknown length: no ETA).

    ``enabled=False`` silences the bar but keeps counting (``done``, ``fps``) and still prints
    :meth:`message` lines, which carry warnings the user must see.
    """

    def __init__(
        self,
        label: str,
        total: int | None = None,
        stream: TextIO | None = None,
        enabled: bool = True,
        min_interval: float = 0.2,
        log_interval: float = 10.0,
    ) -> None:
        self.label = label
        self.total = total
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.done = 0
        self.start = time.perf_counter()
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._interval = min_interval if self._tty else log_interval
        self._last_draw = -float("inf")
        self._line_open = False

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    @property
    def fps(self) -> float:
        elapsed = self.elapsed
        return self.done / elapsed if elapsed > 0 else 0.0

    def eta(self) -> float:
        """Seconds left at the current rate (``nan`` when the total or the rate is unknown)."""
        if self.total is None or self.done == 0:
            return float("nan")
        return max(0, self.total - self.done) / max(self.fps, 1e-9)

    def text(self) -> str:
        total = "?" if self.total is None else str(self.total)
        pct = f" {100.0 * self.done / self.total:5.1f}%" if self.total else ""
        return f"{self.label}: {self.done}/{total} frames{pct}  {self.fps:.2f} fps  ETA {format_duration(self.eta())}"

    def update(self, n: int = 1) -> None:
        self.done += n
        now = time.perf_counter()
        if self.enabled and now - self._last_draw >= self._interval:
            self._draw()
            self._last_draw = now

    def message(self, text: str) -> None:
        """Print ``text`` on its own line (the progress line is redrawn after it)."""
        self._end_line()
        print(text, file=self.stream, flush=True)

    def close(self) -> None:
        """Draw the final state and end the line."""
        if self.enabled:
            self._draw()
            self._end_line()

    def _draw(self) -> None:
        if self._tty:
            self.stream.write("\r" + self.text() + "\x1b[K")
            self._line_open = True
        else:
            self.stream.write(self.text() + "\n")
        self.stream.flush()

    def _end_line(self) -> None:
        if self._line_open:
            self.stream.write("\n")
            self.stream.flush()
            self._line_open = False
