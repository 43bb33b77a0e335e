"""Collected detections -> tracks -> MOTS evaluation (validation and ``segtrack tune``).

:func:`track_and_evaluate` runs one :class:`segtrack.tracking.Tracker` per sequence over the
collected frames in order, exactly as ``segtrack track`` does frame by frame, and scores the
tracks with :func:`segtrack.metrics.evaluate` against the ground truth of the same frames.
"""

from __future__ import annotations

import os
from typing import Any, Iterable, Mapping

import numpy as np

from segtrack.data.dataset_index import MotsDatasetIndex
from segtrack.data.mots_objects import MotsObject, MotsSequence
from segtrack.metrics import evaluate
from segtrack.pipeline.detections import CompactDetections, DetectionCollector, FrameEntry
from segtrack.tracking import TrackedObject, Tracker, TrackerConfig, tracked_to_mots

#: Metric names in the evaluator's per-class report, logged as ``val/<name>_<class>``.
LOGGED_METRICS: tuple[str, ...] = ("sMOTSA", "MOTSA", "MOTSP", "IDS", "HOTA", "DetA", "AssA", "IDF1")


def run_tracker(
    frames: Mapping[int, FrameEntry], tracker_config: TrackerConfig
) -> tuple[list[MotsObject], dict[int, list[TrackedObject]]]:
    """Track one sequence's frames in increasing order with a fresh tracker.

    Returns the MOTS result objects (id column = track id) and the tracked objects per frame.
    Frames missing from ``frames`` are skipped (the tracker simply sees the next one).
    """
    tracker = Tracker(tracker_config)
    objects: list[MotsObject] = []
    tracked: dict[int, list[TrackedObject]] = {}
    for frame in sorted(frames):
        dets = frames[frame]
        if isinstance(dets, CompactDetections):
            dets = dets.expand()
        out = tracker.update(dets)
        tracked[frame] = out
        height, width = dets.height, dets.width
        objects.extend(tracked_to_mots(frame, out, int(height), int(width)))
    return objects, tracked


def load_ground_truth(root: str | os.PathLike, frames_by_seq: Mapping[str, Iterable[int]]) -> dict[str, MotsSequence]:
    """The ground truth of exactly the given frames (``{seq: iterable of frames}``).

    Restricting the ground truth to the predicted frames keeps a partial pass (Lightning's
    ``limit_val_batches``, ``--max-frames``) meaningful instead of counting unseen frames as misses.
    """
    index = MotsDatasetIndex(root)
    gt: dict[str, MotsSequence] = {}
    for seq, frames in frames_by_seq.items():
        if seq not in index or not index.has_annotations(seq):
            raise FileNotFoundError(f"{root}: no ground truth for sequence {seq!r} "
                                    "(expected instances_txt/<seq>.txt or instances/<seq>/)")
        full = index.annotations(seq)
        wanted = set(frames)
        gt[seq] = MotsSequence(name=seq, frames={f: objs for f, objs in full.frames.items() if f in wanted},
                               path=full.path)
    return gt


def flatten_metrics(result: Mapping[str, Any], classes: tuple[str, ...] = ("car", "pedestrian")) -> dict[str, float]:
    """``{"val/sMOTSA_car": ..., ...}`` from the evaluator's report, plus ``val/sMOTSA_mean``."""
    flat: dict[str, float] = {}
    for cls in classes:
        per_class = result.get(cls, {})
        for name in LOGGED_METRICS:
            value = per_class.get(name)
            if isinstance(value, (int, float)):
                flat[f"val/{name}_{cls}"] = float(value)
    smotsa = [flat[f"val/sMOTSA_{c}"] for c in classes if f"val/sMOTSA_{c}" in flat]
    if smotsa:
        flat["val/sMOTSA_mean"] = float(np.mean(smotsa))
    return flat


def track_and_evaluate(
    collector: DetectionCollector,
    root: str | os.PathLike,
    tracker_config: TrackerConfig,
    iou_rule: str = "trackeval",
) -> tuple[dict[str, Any], dict[str, MotsSequence], dict[tuple[str, int], list[TrackedObject]]]:
    """Track every collected sequence and evaluate it against the ground truth under ``root``.

    Returns ``(evaluation report, results per sequence, tracked objects per (seq, frame))``; the
    report is the layout of ``segtrack eval --json``.
    """
    results: dict[str, MotsSequence] = {}
    tracked_frames: dict[tuple[str, int], list[TrackedObject]] = {}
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
