"""Ego poses of one sequence: one 3x4 row-major camera-to-world matrix per line.

World coordinates are those of the camera in the first frame (X right, Y down, Z forward), so
a point ``p_cam`` of frame ``t`` is ``R_t @ p_cam + t_t`` in the world.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from segtrack.geometry.errors import GeometryFileError

#: Largest deviation of ``R @ R.T`` from the identity accepted as a rotation (SLAM output is
#: written with 9 decimals, so a true rotation is orthonormal to about 1e-8).
ROTATION_TOLERANCE = 1e-3


def read_poses(path: str | os.PathLike, num_frames: int | None = None) -> np.ndarray:
    """``float64 [T, 4, 4]`` camera-to-world matrices of ``poses/<seq>.txt``.

    Each line holds 12 numbers; a line with another count, a token that is not a number, or a
    rotation part that is not orthonormal raises :class:`GeometryFileError` naming the file, the
    line and the field. With ``num_frames`` the file must have exactly that many lines.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: pose file not found")
    rows: list[np.ndarray] = []
    with open(path, encoding="utf-8", errors="replace") as handle:
        for line_no, text in enumerate(handle, start=1):
            if not text.strip():
                continue
            tokens = text.split()
            if len(tokens) != 12:
                raise GeometryFileError(path, "pose", f"expected 12 numbers (3x4 row-major camera-to-world), got {len(tokens)}", line=line_no)
            try:
                values = np.array([float(t) for t in tokens], dtype=np.float64)
            except ValueError:
                bad = next(i for i, t in enumerate(tokens) if not _is_float(t))
                raise GeometryFileError(path, f"pose[{bad // 4}][{bad % 4}]", f"expected a number, got {tokens[bad]!r}", line=line_no) from None
            if not np.all(np.isfinite(values)):
                bad = int(np.flatnonzero(~np.isfinite(values))[0])
                raise GeometryFileError(path, f"pose[{bad // 4}][{bad % 4}]", f"expected a finite number, got {tokens[bad]!r}", line=line_no)
            matrix = values.reshape(3, 4)
            error = np.abs(matrix[:, :3] @ matrix[:, :3].T - np.eye(3)).max()
            if error > ROTATION_TOLERANCE:
                raise GeometryFileError(path, "rotation", f"the 3x3 part is not a rotation (|R R^T - I| = {error:.3g})", line=line_no)
            rows.append(matrix)
    if not rows:
        raise GeometryFileError(path, "pose", "no poses in the file; expected one line per frame")
    if num_frames is not None and len(rows) != num_frames:
        raise GeometryFileError(path, "pose", f"expected {num_frames} lines (one per frame), got {len(rows)}")
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3, :] = np.stack(rows)
    return poses


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def to_world(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """``[N, 3]`` camera points of a frame in world coordinates (``pose`` camera-to-world)."""
    return points @ pose[:3, :3].T + pose[:3, 3]


def to_camera(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """``[N, 3]`` world points in the camera of a frame (inverse of :func:`to_world`)."""
    return (points - pose[:3, 3]) @ pose[:3, :3]
