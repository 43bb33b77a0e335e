"""What a run streams with: the network, how it streams (:class:`StreamOptions`) and the tracker config.

Nothing here imports the network code (:mod:`segtrack.models`): the exported-model runner streams a
TorchScript module through the same loop. A run takes any :class:`NetworkSource`: a
:class:`LoadedNetwork` (a network in memory), or a checkpoint file that is only read when the run
gets to it (:class:`segtrack.pipeline.checkpoint.CheckpointFile`, which imports the network code
and so is not imported by this package).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, NamedTuple, Protocol, Union

import torch

from segtrack.pipeline.streaming import STREAMING_KEY, StreamSettings
from segtrack.tracking import TrackerConfig
from segtrack.utils.argtypes import checked_device

if TYPE_CHECKING:  # the exported-model runner streams without importing the network code
    from segtrack.models.config import ModelConfig

TrackerConfigLike = Union[TrackerConfig, Mapping[str, Any], str, os.PathLike, None]


class NetworkSource(Protocol):
    """A network a run can load once its cheaper checks have passed."""

    @property
    def path(self) -> str | None:
        """The file it is read from (an input the outputs must not overwrite), ``None`` if none."""

    def load(self) -> "LoadedNetwork":
        """The network, ready to stream."""


class LoadedNetwork(NamedTuple):
    """A network ready to stream, with what the run needs to know about it.

    ``module``: anything with ``SegTrackNet.stream``'s contract (a ``SegTrackNet`` or an exported
    module). ``config``: its :class:`~segtrack.models.ModelConfig`, or an object with the fields
    the streaming loop reads (``min_size``, ``max_size``, ``temporal``, ``temporal_layers``,
    ``embedding_dim``). ``checkpoint``: the meta dict ``load_network`` returns (``path``,
    ``tracker_config``, ``hyper_parameters``, ...), ``None`` for a network built in memory.
    The same fields in the same order as ``load_network``'s result, so either one fits.
    """

    module: torch.nn.Module
    config: ModelConfig
    checkpoint: Mapping[str, Any] | None = None

    @property
    def path(self) -> str | None:
        """The checkpoint file it came from (``None`` for a network built in memory)."""
        return str(self.checkpoint["path"]) if self.checkpoint is not None else None

    def load(self) -> "LoadedNetwork":
        """Itself: already in memory."""
        return self

    @property
    def recorded_streaming(self) -> Mapping[str, Any] | None:
        """The streaming settings training recorded in the checkpoint (``None`` without one)."""
        if self.checkpoint is None:
            return None
        return self.checkpoint["hyper_parameters"].get(STREAMING_KEY)

    @property
    def recorded_tracker(self) -> Mapping[str, Any] | None:
        """The tracker config training validated with (``None`` without one)."""
        return self.checkpoint.get("tracker_config") if self.checkpoint is not None else None


def check_device(device: str, half: bool = False) -> str:
    """``device`` (``cpu``, ``cuda`` or ``cuda:N``) if this machine can run on it; else a
    ``ValueError`` naming ``--device`` (or ``--half``, which needs CUDA)."""
    device = checked_device(device)
    if half and not device.startswith("cuda"):
        raise ValueError("--half needs a CUDA device (--device cuda); float16 on CPU is not supported")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"--device {device}: CUDA is not available on this machine")
    return device


@dataclass(frozen=True)
class StreamOptions:
    """How the caller asks the network to stream; ``None`` leaves a value to the checkpoint / model.

    ``window`` / ``keep`` / ``mask_threshold``: window length ``T``, frames emitted per window and
    mask probability threshold; ``None``: what the checkpoint recorded (the training window),
    else 8 frames, the temporal module's keep and 0.5 (see :meth:`StreamSettings.resolve`).
    ``input_size``: ``(h, w)`` the network sees, overriding the model config's resize rule.
    ``device``: ``cpu``, ``cuda`` or ``cuda:N``; ``half`` runs the network under float16
    autocast (CUDA only).
    """

    window: int | None = None
    keep: int | None = None
    mask_threshold: float | None = None
    input_size: tuple[int, int] | None = None
    device: str = "cpu"
    half: bool = False

    def check(self) -> None:
        """Raise ``ValueError`` for options no run could use on this machine."""
        check_device(self.device, self.half)
        if self.input_size is not None and (len(self.input_size) != 2 or min(self.input_size) < 1):
            raise ValueError(f"input_size must be (height, width) with positive sides, got {self.input_size}")

    def settings(self, network: LoadedNetwork) -> StreamSettings:
        """The window / keep / offset / mask threshold to run ``network`` with."""
        return StreamSettings.resolve(network.config, network.recorded_streaming, self.window, self.keep,
                                      self.mask_threshold)


def resolve_tracker_config(tracker_config: TrackerConfigLike, from_checkpoint: Mapping[str, Any] | None) -> TrackerConfig:
    """``tracker_config`` as a :class:`TrackerConfig` (a config, its dict or a YAML path); ``None``
    gives the checkpoint's (the tracker the training run validated with), else the defaults."""
    if tracker_config is None:
        return TrackerConfig.from_dict(dict(from_checkpoint)) if from_checkpoint else TrackerConfig()
    if isinstance(tracker_config, TrackerConfig):
        return tracker_config
    if isinstance(tracker_config, Mapping):
        return TrackerConfig.from_dict(dict(tracker_config))
    path = Path(tracker_config)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: tracker config not found")
    return TrackerConfig.from_yaml(path)
