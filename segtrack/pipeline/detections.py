"""Per-frame detections of whole sequences, held compactly until the tracker runs over them.

Validation and ``segtrack tune`` run the network once over every frame of their sequences
(:func:`segtrack.pipeline.stream_detections`) and the tracker afterwards, possibly many times
(one run per candidate tracker config). :class:`DetectionCollector` holds those detections with
masks as COCO RLE (:class:`CompactDetections`), and :func:`score_floor` says which detections no
tracker run can use.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Union

import numpy as np
from segtrack.tracking import FrameDetections, TrackerConfig, decode_rle, encode_crop


def score_floor(config: TrackerConfig) -> float:
    """The lowest score any class of ``config`` lets into the tracker: each class's
    ``score_threshold``, or its ``low_score_threshold`` when that is lower (ByteTrack's second
    association takes detections down to it). Detections below the floor can be dropped before
    tracking without changing the tracks."""
    floors = [min(c.score_threshold, c.low_score_threshold) for c in config.classes.values()]
    return min(floors, default=0.0)


@dataclass
class CompactDetections:
    """One frame's detections with masks as COCO RLE, for holding a whole val split in memory.

    Full-resolution boolean masks of every detection of every KITTI val frame would take
    gigabytes; RLE (lossless) takes a few hundred bytes per mask. Detections below ``min_score``
    are dropped on the way in (pass :func:`score_floor` of the tracker configs that will run).
    """

    boxes: np.ndarray  # float32 [N, 4]
    labels: np.ndarray  # int64 [N]
    scores: np.ndarray  # float32 [N]
    embeddings: np.ndarray  # float32 [N, D]
    rles: list[dict[str, Any]]  # N pycocotools RLE dicts
    height: int
    width: int

    @classmethod
    def from_frame(cls, dets: FrameDetections, min_score: float = 0.0) -> "CompactDetections":
        keep = np.flatnonzero(np.asarray(dets.scores) >= min_score)
        # Encoded from the box crops: pycocotools' strings, without frame-sized arrays.
        rles = [{"size": [dets.height, dets.width], "counts": encode_crop(dets.crops[i]).encode("ascii")} for i in keep.tolist()]
        return cls(np.asarray(dets.boxes)[keep], np.asarray(dets.labels)[keep], np.asarray(dets.scores)[keep],
                   np.asarray(dets.embeddings)[keep], rles, int(dets.height), int(dets.width))

    def expand(self) -> FrameDetections:
        """The ``FrameDetections`` back (masks decoded straight into their box crops)."""
        crops = [decode_rle(rle) for rle in self.rles]
        return FrameDetections(self.boxes, self.labels, self.scores, crops, self.embeddings, size=(self.height, self.width))


FrameEntry = Union[CompactDetections, FrameDetections]


@dataclass
class DetectionCollector:
    """Per-frame detections of a set of sequences, in the tracker's input type.

    ``frames[seq][frame]`` is a :class:`CompactDetections` (or a ``FrameDetections``); a frame
    predicted twice (a distributed sampler padding its share with a repeated sequence) keeps the
    first prediction, so every frame enters the tracker exactly once. ``images`` keeps the RGB
    frames (``uint8 [H, W, 3]``) of at most ``keep_images`` frames for the TensorBoard panels.
    A collector pickles (``torch.distributed.all_gather_object`` sends it between processes).
    """

    keep_images: int = 0
    frames: dict[str, dict[int, FrameEntry]] = field(default_factory=dict)
    images: dict[tuple[str, int], np.ndarray] = field(default_factory=dict)

    def add(self, sequence: str, frame: int, detections: FrameEntry, image: np.ndarray | None = None) -> None:
        seq = self.frames.setdefault(sequence, {})
        if frame in seq:
            return
        seq[frame] = detections
        if image is not None and len(self.images) < self.keep_images:
            self.images[(sequence, frame)] = image

    def wants_image(self) -> bool:
        """Whether the next added frame's image would be kept (copy it only then)."""
        return len(self.images) < self.keep_images

    def merge(self, other: "DetectionCollector") -> None:
        for sequence, frames in other.frames.items():
            for frame, dets in frames.items():
                self.add(sequence, frame, dets)
        for key, image in other.images.items():
            if len(self.images) < self.keep_images and key not in self.images:
                self.images[key] = image

    def __len__(self) -> int:
        return sum(len(f) for f in self.frames.values())
