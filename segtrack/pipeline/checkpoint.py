"""A training checkpoint as a run's network, read only when the run needs it.

A run checks its outputs, options and sources first and loads the network last, so that a wrong
``--out`` or a missing video is reported before seconds go into reading weights.
:class:`CheckpointFile` is that deferred network. It imports the network code
(:mod:`segtrack.models`), so :mod:`segtrack.pipeline` does not import this module: the
exported-model runner streams without it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Mapping

import torch

from segtrack.models.checkpoint import load_network
from segtrack.pipeline.network import LoadedNetwork
from segtrack.pipeline.streaming import STREAMING_KEY


@dataclass(frozen=True)
class CheckpointFile:
    """A segtrack checkpoint (``.ckpt`` written by training), loaded on :meth:`load`."""

    file: str | os.PathLike

    @property
    def path(self) -> str:
        return str(self.file)

    def load(self) -> LoadedNetwork:
        """The trained network, its model config and the checkpoint's meta, on the CPU."""
        return LoadedNetwork(*load_network(self.file, map_location="cpu"))

    def recorded_streaming(self) -> Mapping[str, Any] | None:
        """The streaming settings training recorded (``hyper_parameters["streaming"]``), read
        without loading the weights (memory-mapped); ``None`` when the file has none or cannot be
        read (:meth:`load` then reports why)."""
        try:
            ckpt = torch.load(self.file, map_location="cpu", weights_only=True, mmap=True)
        except Exception:  # a missing or damaged file: the network load names the problem
            return None
        hparams = ckpt.get("hyper_parameters") if isinstance(ckpt, dict) else None
        recorded = hparams.get(STREAMING_KEY) if isinstance(hparams, dict) else None
        return recorded if isinstance(recorded, Mapping) else None
