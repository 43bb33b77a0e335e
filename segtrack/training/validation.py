"""Validation by the real pipeline: network detections -> tracker -> MOTS evaluation.

During a validation epoch the module feeds every val window's per-frame detections into a
:class:`DetectionCollector`; at the epoch end :func:`track_and_evaluate` runs one
``segtrack.tracking.Tracker`` per sequence over the frames in order and scores the tracks with
``segtrack.metrics.evaluate`` against the ground truth of the same frames.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from segtrack.data.mots_txt import MotsObject, MotsSequence

# Metric names in the evaluator's per-class JSON -> the name logged as ``val/<name>_<class>``.
LOGGED_METRICS: tuple[str, ...] = ("sMOTSA", "MOTSA", "MOTSP", "IDS", "HOTA", "DetA", "AssA", "IDF1")
# Alternative spellings an evaluator may use for the same quantity.
_ALIASES: dict[str, tuple[str, ...]] = {"IDS": ("IDS", "IDSW", "ID_switches")}


@dataclass
class CompactDetections:
    """One frame's detections with masks as COCO RLE, for holding a whole val split in memory.

    Full-resolution boolean masks of every detection of every KITTI val frame would take
    gigabytes; RLE takes a few hundred bytes per mask. Detections below ``min_score`` are dropped
    on the way in: the tracker ignores them anyway (its lowest per-class ``score_threshold``).
    """

    boxes: np.ndarray  # float32 [N, 4]
    labels: np.ndarray  # int64 [N]
    scores: np.ndarray  # float32 [N]
    embeddings: np.ndarray  # float32 [N, D]
    rles: list[dict[str, Any]]  # N pycocotools RLE dicts
    height: int
    width: int

    @classmethod
    def from_frame(cls, dets: Any, min_score: float = 0.0) -> "CompactDetections":
        from pycocotools import mask as mask_utils

        keep = np.asarray(dets.scores) >= min_score
        masks = np.asarray(dets.masks)[keep]
        height, width = masks.shape[-2:]
        rles = mask_utils.encode(np.asfortranarray(masks.transpose(1, 2, 0).astype(np.uint8))) if len(masks) else []
        return cls(np.asarray(dets.boxes)[keep], np.asarray(dets.labels)[keep], np.asarray(dets.scores)[keep],
                   np.asarray(dets.embeddings)[keep], list(rles), int(height), int(width))

    def expand(self) -> Any:
        """The ``segtrack.tracking.FrameDetections`` (boolean ``[N, H, W]`` masks) back."""
        from pycocotools import mask as mask_utils

        from segtrack.tracking import FrameDetections

        if self.rles:
            masks = mask_utils.decode(self.rles).transpose(2, 0, 1).astype(bool)
        else:
            masks = np.zeros((0, self.height, self.width), dtype=bool)
        return FrameDetections(self.boxes, self.labels, self.scores, masks, self.embeddings)


@dataclass
class DetectionCollector:
    """Per-frame detections of the val sequences, in the tracker's input type.

    ``frames[seq][frame]`` is a :class:`CompactDetections` (or a ``FrameDetections``); a frame predicted twice
    (overlapping windows, or a distributed sampler padding its last batch) keeps the first
    prediction, so every frame enters the tracker exactly once. ``images`` keeps the RGB frames
    (``uint8 [H, W, 3]``) of at most ``keep_images`` frames for the TensorBoard panels.
    """

    keep_images: int = 0
    frames: dict[str, dict[int, Any]] = field(default_factory=dict)
    images: dict[tuple[str, int], np.ndarray] = field(default_factory=dict)

    def add(self, sequence: str, frame: int, detections: Any, image: np.ndarray | None = None) -> None:
        seq = self.frames.setdefault(sequence, {})
        if frame in seq:
            return
        seq[frame] = detections
        if image is not None and len(self.images) < self.keep_images:
            self.images[(sequence, frame)] = image

    def merge(self, other: "DetectionCollector") -> None:
        for sequence, frames in other.frames.items():
            for frame, dets in frames.items():
                self.add(sequence, frame, dets)
        for key, image in other.images.items():
            if len(self.images) < self.keep_images and key not in self.images:
                self.images[key] = image

    def __len__(self) -> int:
        return sum(len(f) for f in self.frames.values())


def resize_detections(det: dict[str, np.ndarray], size: tuple[int, int]) -> dict[str, np.ndarray]:
    """Network detections (NumPy) at the network's input size, resized to ``size = (H, W)``.

    ``masks`` are ``float [N, 1, h, w]`` probabilities, resized bilinearly (thresholding happens
    after, at the target size, like upsampling Mask R-CNN's masks); ``boxes [N, 4]`` are scaled.
    Used when the data module shrinks frames (``scale`` / ``max_size``) but the ground truth keeps
    the annotation size.
    """
    import cv2

    masks = det["masks"]
    h, w = masks.shape[-2:]
    height, width = size
    if (h, w) == (height, width):
        return det
    out = dict(det)
    n = masks.shape[0]
    flat = masks.reshape(n, h, w)
    resized = np.empty((n, 1, height, width), dtype=np.float32)
    for i in range(n):
        resized[i, 0] = cv2.resize(flat[i].astype(np.float32), (width, height), interpolation=cv2.INTER_LINEAR)
    out["masks"] = resized
    scale = np.array([width / w, height / h, width / w, height / h], dtype=np.float32)
    out["boxes"] = det["boxes"].astype(np.float32) * scale
    return out


def run_tracker(
    frames: Mapping[int, Any], tracker_config: Any
) -> tuple[list[MotsObject], dict[int, list[Any]]]:
    """Track one sequence's frames in increasing order with a fresh tracker.

    Returns the MOTS result objects (id column = track id) and the tracked objects per frame.
    Frames missing from ``frames`` are skipped (the tracker simply sees the next one).
    """
    from segtrack.tracking import Tracker, tracked_to_mots

    tracker = Tracker(tracker_config)
    objects: list[MotsObject] = []
    tracked: dict[int, list[Any]] = {}
    for frame in sorted(frames):
        dets = frames[frame]
        if isinstance(dets, CompactDetections):
            dets = dets.expand()
        out = tracker.update(dets)
        tracked[frame] = out
        height, width = dets.masks.shape[-2:]
        objects.extend(tracked_to_mots(frame, out, int(height), int(width)))
    return objects, tracked


def load_ground_truth(root: str | os.PathLike, frames_by_seq: Mapping[str, Any]) -> dict[str, MotsSequence]:
    """The ground truth of exactly the given frames (``{seq: iterable of frames}``).

    Restricting the ground truth to the predicted frames keeps a partial validation pass (the
    sanity check, ``limit_val_batches``) meaningful instead of counting unseen frames as misses.
    """
    from segtrack.data.dataset_index import MotsDatasetIndex

    index = MotsDatasetIndex(root)
    gt: dict[str, MotsSequence] = {}
    for seq, frames in frames_by_seq.items():
        if seq not in index or not index.has_annotations(seq):
            raise FileNotFoundError(f"{root}: no ground truth for val sequence {seq!r} "
                                    "(expected instances_txt/<seq>.txt or instances/<seq>/)")
        full = index.annotations(seq)
        wanted = set(frames)
        gt[seq] = MotsSequence(name=seq, frames={f: objs for f, objs in full.frames.items() if f in wanted},
                               path=full.path)
    return gt


def _lookup(metrics: Mapping[str, Any], name: str) -> float | None:
    for key in _ALIASES.get(name, (name,)):
        if key in metrics and isinstance(metrics[key], (int, float)):
            return float(metrics[key])
    return None


def flatten_metrics(result: Mapping[str, Any], classes: tuple[str, ...] = ("car", "pedestrian")) -> dict[str, float]:
    """``{"val/sMOTSA_car": ..., ...}`` from the evaluator's JSON, plus ``val/sMOTSA_mean``."""
    flat: dict[str, float] = {}
    for cls in classes:
        per_class = result.get(cls, {})
        for name in LOGGED_METRICS:
            value = _lookup(per_class, name)
            if value is not None:
                flat[f"val/{name}_{cls}"] = value
    smotsa = [flat[f"val/sMOTSA_{c}"] for c in classes if f"val/sMOTSA_{c}" in flat]
    if smotsa:
        flat["val/sMOTSA_mean"] = float(np.mean(smotsa))
    return flat


def track_and_evaluate(
    collector: DetectionCollector,
    root: str | os.PathLike,
    tracker_config: Any,
    iou_rule: str = "trackeval",
) -> tuple[dict[str, Any], dict[str, MotsSequence], dict[tuple[str, int], list[Any]]]:
    """Track every collected sequence and evaluate it against the ground truth under ``root``.

    Returns ``(evaluation JSON, results per sequence, tracked objects per (seq, frame))``.
    """
    from segtrack.metrics import evaluate

    results: dict[str, MotsSequence] = {}
    tracked_frames: dict[tuple[str, int], list[Any]] = {}
    for seq, frames in collector.frames.items():
        objects, tracked = run_tracker(frames, tracker_config)
        results[seq] = MotsSequence.from_objects(seq, objects)
        # A frame without tracks must still exist so the evaluator counts its misses.
        for frame in frames:
            results[seq].frames.setdefault(frame, [])
        tracked_frames.update({(seq, f): objs for f, objs in tracked.items()})
    gt = load_ground_truth(root, {seq: frames.keys() for seq, frames in collector.frames.items()})
    lengths = {seq: max(frames) + 1 for seq, frames in collector.frames.items()}
    metrics = evaluate(gt, results, lengths, iou_rule=iou_rule)
    return metrics, results, tracked_frames
