"""KITTI tracking labels (``label_02/<seq>.txt``): one 3D box per object per frame.

Columns: ``frame track_id type truncated occluded alpha x1 y1 x2 y2 h w l X Y Z rotation_y``;
``X Y Z`` is the bottom centre of the 3D box in the left colour camera (metres, X right, Y down,
Z forward), ``h w l`` its size. ``DontCare`` lines (track id -1) are skipped.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from segtrack.geometry.errors import GeometryFileError

COLUMNS = ("frame", "track_id", "type", "truncated", "occluded", "alpha", "x1", "y1", "x2", "y2", "h", "w", "l", "X", "Y", "Z", "rotation_y")
TYPES = ("Car", "Van", "Truck", "Pedestrian", "Person", "Person_sitting", "Cyclist", "Tram", "Misc", "DontCare")


@dataclass(frozen=True)
class Label3D:
    """One labelled object in one frame (0-based frame)."""

    frame: int
    track_id: int
    type: str
    truncated: int
    occluded: int
    box2d: tuple[float, float, float, float]  # x1, y1, x2, y2 pixels
    size: tuple[float, float, float]  # h, w, l metres
    location: tuple[float, float, float]  # X, Y, Z metres, bottom centre
    rotation_y: float


def read_labels(path: str | os.PathLike) -> dict[tuple[int, int], Label3D]:
    """``(frame, track_id) -> Label3D`` of one label file, ``DontCare`` left out.

    A line with a column count other than 17, a number that does not parse or an unknown type
    raises :class:`GeometryFileError` naming the file, the line and the column.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: label file not found")
    labels: dict[tuple[int, int], Label3D] = {}
    with open(path, encoding="utf-8", errors="replace") as handle:
        for line_no, text in enumerate(handle, start=1):
            tokens = text.split()
            if not tokens:
                continue
            if len(tokens) != len(COLUMNS):
                raise GeometryFileError(path, "line", f"expected {len(COLUMNS)} columns ({' '.join(COLUMNS)}), got {len(tokens)}", line=line_no)
            kind = tokens[2]
            if kind not in TYPES:
                raise GeometryFileError(path, "type", f"expected one of {', '.join(TYPES)}, got {kind!r}", line=line_no)
            numbers: list[float] = []
            for column, token in zip(COLUMNS, tokens):
                if column == "type":
                    continue
                try:
                    numbers.append(float(token))
                except ValueError:
                    raise GeometryFileError(path, column, f"expected a number, got {token!r}", line=line_no) from None
            frame, track_id, truncated, occluded = (int(v) for v in numbers[:4])
            if kind == "DontCare":
                continue
            key = (frame, track_id)
            if key in labels:
                raise GeometryFileError(path, "track_id", f"track {track_id} appears twice in frame {frame}", line=line_no)
            labels[key] = Label3D(
                frame=frame,
                track_id=track_id,
                type=kind,
                truncated=truncated,
                occluded=occluded,
                box2d=(numbers[5], numbers[6], numbers[7], numbers[8]),
                size=(numbers[9], numbers[10], numbers[11]),
                location=(numbers[12], numbers[13], numbers[14]),
                rotation_y=numbers[15],
            )
    return labels
