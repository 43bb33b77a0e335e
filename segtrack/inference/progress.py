"""Progress of one sequence on stderr, drawn by tqdm: frames done, frames per second, time left.

On a terminal tqdm redraws its bar in place (at most 5 times a second). Anywhere else (CI logs,
``> file``) a redrawn bar would pile up as one endless line of carriage returns, so each draw
becomes one short plain line instead, at most every ``log_interval`` seconds (and one at the start
and the end of the sequence). :meth:`FrameProgress.message` prints a warning on a line of its own
without garbling the bar, also when the bar is switched off.
"""

from __future__ import annotations

import sys
from typing import TextIO

from tqdm import tqdm

#: A log line, e.g. ``0003: 120/300 frames 40% [00:41<01:02, 2.90frame/s]``.
LOG_FORMAT = "{desc}: {n_fmt}/{total_fmt} frames {percentage:.0f}% [{elapsed}<{remaining}, {rate_fmt}]"
#: A log line for a source of unknown length (no percentage, no time left).
LOG_FORMAT_NO_TOTAL = "{desc}: {n_fmt} frames [{elapsed}, {rate_fmt}]"


class FrameProgress:
    """The bar of one sequence of ``total`` frames (``None``: unknown length, no time left).

    ``enabled=False`` draws nothing; :meth:`message` lines (warnings the user must see) are still
    printed.
    """

    def __init__(
        self,
        label: str,
        total: int | None = None,
        *,
        enabled: bool = True,
        stream: TextIO | None = None,
        log_interval: float = 10.0,
    ) -> None:
        self.stream = sys.stderr if stream is None else stream
        terminal = bool(getattr(self.stream, "isatty", lambda: False)())
        self._out: TextIO = self.stream if terminal else _LineLog(self.stream)  # type: ignore[assignment]
        log_format = LOG_FORMAT if total else LOG_FORMAT_NO_TOTAL
        self._bar = tqdm(
            total=total,
            desc=label,
            unit="frame",
            file=self._out,
            disable=not enabled,
            mininterval=0.2 if terminal else log_interval,
            # Check the clock at every frame: tqdm's adaptive count would let its monitor thread
            # force extra redraws (two log lines within a second).
            miniters=1,
            dynamic_ncols=terminal,
            bar_format=None if terminal else log_format,
            leave=True,
        )

    def update(self, n: int = 1) -> None:
        self._bar.update(n)

    def message(self, text: str) -> None:
        """Print ``text`` on its own line (the bar is redrawn below it)."""
        tqdm.write(text, file=self._out if not self._bar.disable else self.stream)
        self.stream.flush()

    def close(self) -> None:
        """Draw the final state and end the line."""
        self._bar.close()

    def __enter__(self) -> "FrameProgress":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _LineLog:
    """A text stream for tqdm that writes each redraw (``"\\r" + text + padding``) as one line.

    Bare carriage returns, padding and the newline tqdm ends its bar with carry nothing in a log
    and are dropped.
    """

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        line = text.replace("\r", "").rstrip()
        if line:
            self._stream.write(line + "\n")
        return len(text)

    def flush(self) -> None:
        self._stream.flush()
