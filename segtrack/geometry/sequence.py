"""The KITTI tracking files of one sequence: intrinsics, 3D labels and ego poses."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from segtrack.geometry.calib import CameraIntrinsics, read_calib
from segtrack.geometry.labels import Label3D, read_labels
from segtrack.geometry.poses import read_poses


@dataclass(frozen=True)
class SequenceGeometry:
    """``camera``, ``labels`` (``(frame, track_id) -> Label3D``) and ``poses`` (``[T, 4, 4]``,
    camera-to-world, one per frame) of one sequence."""

    name: str
    camera: CameraIntrinsics
    labels: dict[tuple[int, int], Label3D]
    poses: np.ndarray


def load_sequence_geometry(kitti_tracking: str | os.PathLike, name: str) -> SequenceGeometry:
    """``calib/<name>.yaml``, ``label_02/<name>.txt`` and ``poses/<name>.txt`` under ``kitti_tracking``."""
    root = Path(kitti_tracking)
    return SequenceGeometry(
        name=name,
        camera=read_calib(root / "calib" / f"{name}.yaml"),
        labels=read_labels(root / "label_02" / f"{name}.txt"),
        poses=read_poses(root / "poses" / f"{name}.txt"),
    )
