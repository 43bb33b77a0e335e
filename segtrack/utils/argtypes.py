"""argparse value types shared by the command-line entry points."""

from __future__ import annotations

import argparse


def positive_int(text: str) -> int:
    """An integer >= 1, else an argparse error that quotes the value."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def image_size(text: str) -> tuple[int, int]:
    """``HEIGHTxWIDTH`` (e.g. ``192x320``) as ``(height, width)``."""
    parts = text.lower().split("x")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected HEIGHTxWIDTH (e.g. 192x320), got {text!r}")
    try:
        return (positive_int(parts[0]), positive_int(parts[1]))
    except argparse.ArgumentTypeError:
        # Quote the whole value: "got ''" for '192x' does not say which part was wrong.
        raise argparse.ArgumentTypeError(
            f"expected HEIGHTxWIDTH with positive integers (e.g. 192x320), got {text!r}"
        ) from None


def checked_device(text: str) -> str:
    """``cpu``, ``cuda`` or ``cuda:N``; a ``ValueError`` naming ``--device`` otherwise.

    A plain check rather than an argparse type, so that the CLI reports it as a command error
    (exit status 2 from ``main``) after the other arguments parsed.
    """
    device = str(text)
    if not (device in ("cpu", "cuda") or (device.startswith("cuda:") and device[5:].isdigit())):
        raise ValueError(f"--device: expected cpu, cuda or cuda:N, got {device!r}")
    return device


def number_list(text: str) -> list[float]:
    """Comma-separated numbers (``0.5,0.7,0.9``); an empty string is the empty list."""
    if not text.strip():
        return []
    values: list[float] = []
    for part in text.split(","):
        try:
            values.append(float(part))
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected comma-separated numbers (e.g. 0.5,0.7,0.9), got {text!r}") from None
    return values
