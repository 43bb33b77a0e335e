"""Camera intrinsics of one sequence, read from an OpenCV YAML file (``cv2.FileStorage``).

The files follow the ORB-SLAM3 stereo settings layout: ``Camera.fx``, ``Camera.fy``,
``Camera.cx``, ``Camera.cy``, ``Camera.width``, ``Camera.height`` and ``Camera.bf`` (stereo
baseline times fx, in pixel metres). Pixel coordinates put the centre of pixel ``(0, 0)`` at
``(0, 0)``, as KITTI's calibration does.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import cv2

from segtrack.geometry.errors import GeometryFileError

#: Fields a calibration file must hold, in the order they are checked.
REQUIRED_FIELDS = ("Camera.fx", "Camera.fy", "Camera.cx", "Camera.cy", "Camera.width", "Camera.height")


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels; ``baseline`` in metres (``None`` without a stereo partner)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    baseline: float | None = None

    def __post_init__(self) -> None:
        for name in ("fx", "fy"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: expected a positive focal length in pixels, got {value}")
        for name in ("cx", "cy"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name}: expected a finite principal point, got {getattr(self, name)}")
        if self.width < 1 or self.height < 1:
            raise ValueError(f"width/height: expected a positive image size, got {self.width}x{self.height}")
        if self.baseline is not None and not (math.isfinite(self.baseline) and self.baseline > 0):
            raise ValueError(f"baseline: expected a positive stereo baseline in metres, got {self.baseline}")


def read_calib(path: str | os.PathLike) -> CameraIntrinsics:
    """Read ``calib/<seq>.yaml``; :class:`GeometryFileError` names the file and the field."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: calibration file not found")
    try:
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    # A parse error comes out of the bindings as cv2.error, or as SystemError wrapping it.
    except (cv2.error, SystemError):
        raise GeometryFileError(path, "<yaml>", "not an OpenCV YAML file (parse error)") from None
    try:
        if not storage.isOpened():
            raise GeometryFileError(path, "<yaml>", "not an OpenCV YAML file")
        values: dict[str, float] = {}
        for key in REQUIRED_FIELDS + ("Camera.bf",):
            node = storage.getNode(key)
            if node.empty() or node.isNone():
                if key == "Camera.bf":
                    continue
                raise GeometryFileError(path, key, "missing; expected a number")
            if not node.isReal() and not node.isInt():
                raise GeometryFileError(path, key, f"expected a number, got {node.string()!r}")
            value = float(node.real())
            if not math.isfinite(value):
                raise GeometryFileError(path, key, f"expected a finite number, got {value}")
            values[key] = value
    finally:
        storage.release()
    for key in ("Camera.fx", "Camera.fy", "Camera.width", "Camera.height", "Camera.bf"):
        if key in values and values[key] <= 0:
            raise GeometryFileError(path, key, f"expected a positive number, got {values[key]:g}")
    for key in ("Camera.width", "Camera.height"):
        if values[key] != int(values[key]):
            raise GeometryFileError(path, key, f"expected an integer pixel count, got {values[key]:g}")
    bf = values.get("Camera.bf")
    return CameraIntrinsics(
        fx=values["Camera.fx"],
        fy=values["Camera.fy"],
        cx=values["Camera.cx"],
        cy=values["Camera.cy"],
        width=int(values["Camera.width"]),
        height=int(values["Camera.height"]),
        baseline=None if bf is None else bf / values["Camera.fx"],
    )
