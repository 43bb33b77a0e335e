"""The per-sequence progress display (tqdm): log lines, terminal redraws, warnings, --quiet."""

from __future__ import annotations

import io
import re

import pytest

from segtrack.inference.progress import FrameProgress


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


class Clock:
    """A fake ``time.time`` for tqdm, moved by hand."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def clock(monkeypatch: pytest.MonkeyPatch) -> Clock:
    fake = Clock()
    monkeypatch.setattr("tqdm.std.time", fake)
    return fake


def test_log_gets_one_plain_line_per_interval_with_frames_rate_and_time_left(clock: Clock) -> None:
    log = io.StringIO()
    bar = FrameProgress("0003", total=100, stream=log, log_interval=10.0)
    for _ in range(30):  # 30 frames in 30 s at 1 fps: a line at most every 10 s, not one per frame
        clock.now += 1.0
        bar.update()
    bar.close()
    lines = log.getvalue().split("\n")
    assert lines[-1] == "" and "\r" not in log.getvalue()
    lines = lines[:-1]
    assert lines[0] == "0003: 0/100 frames 0% [00:00<?, ?frame/s]"
    # The start, then one line per 10 s (never two close together), then the end.
    assert [int(line.split()[1].split("/")[0]) for line in lines] == [0, 10, 20, 30, 30]
    assert lines[1] == "0003: 10/100 frames 10% [00:10<01:30,  1.00frame/s]"
    last = lines[-1]
    assert last.startswith("0003: 30/100 frames 30% [00:30<01:10, ")  # 70 frames left at 1 frame/s
    assert re.search(r"1\.00frame/s\]$", last), last


def test_unknown_length_has_no_percentage_or_time_left(clock: Clock) -> None:
    log = io.StringIO()
    bar = FrameProgress("clip", total=None, stream=log)
    for _ in range(4):
        clock.now += 0.5
        bar.update()
    bar.close()
    assert log.getvalue().splitlines()[-1] == "clip: 4 frames [00:02,  2.00frame/s]"


def test_warning_gets_its_own_line_in_a_log_and_on_a_terminal(clock: Clock) -> None:
    log = io.StringIO()
    bar = FrameProgress("0003", total=10, stream=log, log_interval=0.0)
    clock.now += 1.0
    bar.update(4)
    bar.message("warning: clip.avi: frame 2 skipped: cannot decode")
    bar.close()
    lines = log.getvalue().splitlines()
    assert "warning: clip.avi: frame 2 skipped: cannot decode" in lines
    assert all(line.startswith("0003: ") for line in lines if not line.startswith("warning"))

    tty = Terminal()
    bar = FrameProgress("0003", total=10, stream=tty)
    clock.now += 1.0
    bar.update(4)
    bar.message("warning: frame 2 skipped")
    bar.close()
    text = tty.getvalue()
    # The bar is redrawn in place (carriage returns), the warning ends on a newline of its own.
    assert "\r0003:  40%|" in text and "4/10" in text
    assert "\rwarning: frame 2 skipped\n" in text
    assert text.endswith("\n")


def test_disabled_bar_draws_nothing_but_still_prints_warnings() -> None:
    log = io.StringIO()
    bar = FrameProgress("x", total=None, stream=log, enabled=False)
    bar.update(3)
    bar.message("warning: y")
    bar.close()
    assert log.getvalue() == "warning: y\n"
