"""Errors of the geometry layer. Each names the file (and line, where there is one) and the field."""

from __future__ import annotations

import os


class GeometryFileError(ValueError):
    """A calibration, pose, label or geometry config file does not hold what is expected.

    ``str(err)`` reads ``<path>[:<line>]: <field>: <what is wrong>``.
    """

    def __init__(self, path: str | os.PathLike | None, field: str, message: str, line: int | None = None) -> None:
        self.path = None if path is None else str(path)
        self.field = field
        self.line = line
        where = self.path or "<input>"
        if line is not None:
            where = f"{where}:{line}"
        super().__init__(f"{where}: {field}: {message}")
