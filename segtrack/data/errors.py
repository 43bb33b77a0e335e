"""Errors raised by the data layer. Each names the file (and line, where there is one)."""

from __future__ import annotations

import os


class MotsFormatError(ValueError):
    """A MOTS annotation or result file does not follow the format.

    ``str(err)`` reads ``<path>:<line>: <what is wrong>`` (the line part is left out when the
    problem is not tied to one line).
    """

    def __init__(self, path: str | os.PathLike | None, line: int | None, message: str) -> None:
        self.path = None if path is None else str(path)
        self.line = line
        self.message = message
        where = self.path or "<input>"
        if line is not None:
            where = f"{where}:{line}"
        super().__init__(f"{where}: {message}")


class DatasetLayoutError(FileNotFoundError):
    """A dataset root does not have the expected KITTI MOTS layout."""
