"""Training with Lightning: ``SegTrackModule``, ``MotsDataModule``, ``load_network``, ``SegTrackCLI``.

Import what you need from the submodules; this package imports Lightning, the network and the
tracker lazily so ``from segtrack.training import load_network`` stays cheap.
"""

from __future__ import annotations

from typing import Any

__all__ = ["CheckpointError", "MotsDataModule", "SegTrackModule", "load_network", "read_checkpoint"]


def __getattr__(name: str) -> Any:
    if name in ("load_network", "read_checkpoint", "CheckpointError"):
        from segtrack.training import checkpoint

        return getattr(checkpoint, name)
    if name == "SegTrackModule":
        from segtrack.training.module import SegTrackModule

        return SegTrackModule
    if name == "MotsDataModule":
        from segtrack.training.datamodule import MotsDataModule

        return MotsDataModule
    raise AttributeError(f"module 'segtrack.training' has no attribute {name!r}")
