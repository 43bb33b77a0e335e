"""Training with Lightning: ``SegTrackModule``, ``MotsDataModule``, ``load_network``, ``SegTrackCLI``.

The configs name ``segtrack.training.SegTrackModule`` and ``segtrack.training.MotsDataModule``
as their ``class_path``. Reading a checkpoint without Lightning: :mod:`segtrack.models.checkpoint`.
"""

from __future__ import annotations

from segtrack.training.checkpoint import CheckpointError, load_network, read_checkpoint
from segtrack.training.datamodule import MotsDataModule
from segtrack.training.module import SegTrackModule

__all__ = ["CheckpointError", "MotsDataModule", "SegTrackModule", "load_network", "read_checkpoint"]
