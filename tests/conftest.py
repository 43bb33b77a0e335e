"""Shared fixtures: paths to the real data in ../shared/data (skipped with a clear message if absent)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("SEGTRACK_SHARED_DATA", REPO_ROOT.parent / "shared" / "data"))
KITTI_MOTS = SHARED_DATA / "kitti_mots"
CAR_VIDEO = SHARED_DATA / "videos" / "car-detection.mp4"


@pytest.fixture(scope="session")
def kitti_mots_dir() -> Path:
    if not (KITTI_MOTS / "instances_txt").is_dir():
        pytest.skip(f"real KITTI MOTS annotations not found at {KITTI_MOTS} (set SEGTRACK_SHARED_DATA)")
    return KITTI_MOTS


@pytest.fixture(scope="session")
def car_video() -> Path:
    if not CAR_VIDEO.is_file():
        pytest.skip(f"real video not found at {CAR_VIDEO} (set SEGTRACK_SHARED_DATA)")
    return CAR_VIDEO


def pytest_configure(config: pytest.Config) -> None:
    # The suite runs tiny convolutions on a 2-core machine: one intra-op thread is much faster
    # there than the default (thread start-up dominates), and keeps parallel helpers from
    # oversubscribing the cores.
    try:
        import torch
    except ImportError:  # the data/metrics layers do not need torch
        return
    torch.set_num_threads(1)
