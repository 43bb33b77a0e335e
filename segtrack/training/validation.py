"""Validation during training is the pipeline users run: ``segtrack track`` + ``segtrack eval``.

The val dataloader yields whole sequences (:class:`ValSequence`, frames read lazily in order).
Each validation step streams one sequence through the network with
:func:`segtrack.pipeline.stream_detections`, the loop ``segtrack track`` runs (the same window,
keep/offset schedule, carried recurrent state and mask resizing, :func:`stream_settings`), and
keeps its detections in a :class:`~segtrack.pipeline.DetectionCollector` above the tracker's
score floor. At the epoch end :func:`segtrack.pipeline.track_and_evaluate` runs the tracker the
checkpoint carries over every sequence and scores it, so ``val/*`` equals what ``segtrack track``
with that checkpoint and ``segtrack eval`` report on the val sequences.

Under DDP each rank streams its share of the sequences (Lightning's distributed sampler) and
:func:`gather_collectors` gives every rank the union before scoring.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Iterator, NamedTuple, Sequence

import cv2
import numpy as np
import torch
import torch.distributed as dist

from segtrack.data.errors import DatasetLayoutError
from segtrack.models.config import ModelConfig
from segtrack.pipeline import (
    DEFAULT_WINDOW,
    CompactDetections,
    DetectionCollector,
    StreamSettings,
    score_floor,
    stream_detections,
)
from segtrack.tracking import TrackerConfig


class SequenceFrame(NamedTuple):
    """One frame of a val sequence: ``index`` (0-based KITTI number) and ``image`` (``uint8 [H, W, 3]`` RGB)."""

    index: int
    image: np.ndarray


class ValSequence:
    """One val sequence: its name and ``(frame index, image path)`` pairs, read in order.

    Iterating reads one frame at a time (cv2, RGB, as ``segtrack track`` reads a KITTI sequence
    folder), so a whole KITTI sequence never sits in memory. ``windows`` (optional) gives the
    sequence's annotated training-style windows, for ``val_loss``.
    """

    def __init__(self, name: str, frames: Sequence[tuple[int, Path]],
                 windows: Callable[[], Iterator[Any]] | None = None) -> None:
        self.name = name
        self.frames = list(frames)
        self._windows = windows

    def __len__(self) -> int:
        return len(self.frames)

    def __iter__(self) -> Iterator[SequenceFrame]:
        for index, path in self.frames:
            bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if bgr is None:
                raise DatasetLayoutError(f"{path}: cannot read the image (frame {index} of val sequence {self.name})")
            yield SequenceFrame(index, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))

    def windows(self) -> Iterator[Any]:
        """``(images, targets, info)`` windows of this sequence (``MotsWindowDataset`` items)."""
        if self._windows is None:
            raise ValueError(f"val sequence {self.name}: no annotated windows (val_loss needs the data module's)")
        return self._windows()

    def __repr__(self) -> str:
        return f"ValSequence({self.name!r}, {len(self.frames)} frames)"


def stream_settings(model_config: ModelConfig, datamodule: Any, mask_threshold: float) -> StreamSettings:
    """What validation streams with, and what the checkpoint records for inference: the data
    module's ``val_window`` (its training ``window`` unless set), else 8 frames; keep/offset by
    the temporal module's rule; ``mask_threshold`` of the training module."""
    window = getattr(datamodule, "val_window", None) or getattr(datamodule, "window", None) or DEFAULT_WINDOW
    return StreamSettings.resolve(model_config, None, int(window), None, mask_threshold)


def collect_sequence(
    net: torch.nn.Module,
    model_config: ModelConfig,
    sequence: ValSequence,
    settings: StreamSettings,
    tracker_config: TrackerConfig,
    collector: DetectionCollector,
    device: torch.device | str,
) -> None:
    """Stream ``sequence`` through ``net`` and add every frame's detections to ``collector``.

    Detections below :func:`segtrack.pipeline.score_floor` of ``tracker_config`` (each class's
    lowest of ``score_threshold`` and ``low_score_threshold``) are dropped, in the network
    already (no mask is pasted or resized for them): the tracker never uses them. The first
    frames' images are kept for the TensorBoard panels.
    """
    floor = score_floor(tracker_config)
    for frame, dets in stream_detections(net, model_config, sequence, settings.window, settings.keep, settings.offset,
                                         device, False, None, settings.mask_threshold, min_score=floor):
        image = frame.image if collector.wants_image() else None
        collector.add(sequence.name, frame.index, CompactDetections.from_frame(dets, floor), image)


def gather_collectors(collector: DetectionCollector, world_size: int) -> DetectionCollector:
    """The union of every rank's collector, on every rank (``torch.distributed.all_gather_object``).

    A frame two ranks streamed (the distributed sampler pads a rank's share by repeating a
    sequence) keeps one prediction: both ranks computed the same detections for it.
    """
    gathered: list[Any] = [None] * world_size
    dist.all_gather_object(gathered, collector)
    merged = DetectionCollector(keep_images=collector.keep_images)
    for part in gathered:
        merged.merge(part)
    return merged
