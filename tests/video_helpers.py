"""Helpers shared by the inference tests (not a test module)."""

from __future__ import annotations

from pathlib import Path


def corrupt_mjpeg_frames(path: Path, frames: list[int]) -> None:
    """Zero the start of the JPEG data of the given frames of an MJPEG video (the decoder then rejects them)."""
    data = bytearray(path.read_bytes())
    starts = [i for i in range(len(data) - 1) if data[i] == 0xFF and data[i + 1] == 0xD8]
    for f in frames:
        data[starts[f] : starts[f] + 200] = bytes(200)
    path.write_bytes(bytes(data))
