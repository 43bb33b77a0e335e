"""Tune the tracker's per-class options for a trained network on labelled sequences.

Track R-CNN tuned its tracker's thresholds per class on training data; the right score
threshold depends on how confident a particular network is (a briefly trained one scores many
false positives highly), and the embedding distance on its embedding scale. :func:`tune_tracker`
runs the network once over the sequences (:func:`collect_detections`), then, for each class in
turn, runs the tracker and the evaluator once per candidate value and keeps the value with the
best sMOTSA for that class (coordinate ascent: score thresholds first, then, if candidates are
given, the low-score thresholds of ByteTrack's second association, then embedding distances, each
with the other class's values fixed), and last, if candidates are given, the global
``overlap_priority`` by the mean sMOTSA of both classes. A candidate replaces the current value
only if it scores strictly better, so ties keep the base config's value.

Tune on training sequences and report on held-out ones: values picked on the evaluation split
flatter the model. ``segtrack tune`` wraps this (see ``segtrack tune --help``).
"""

from __future__ import annotations

import copy
import math
import os
from dataclasses import dataclass, field
from typing import Any, Sequence

from segtrack.data.mots_objects import CAR, CLASS_NAMES, PEDESTRIAN
from segtrack.inference.sources import open_sources
from segtrack.pipeline import (
    CompactDetections,
    DetectionCollector,
    NetworkSource,
    StreamOptions,
    TrackerConfigLike,
    resolve_tracker_config,
    score_floor,
    stream_detections,
    track_and_evaluate,
)
from segtrack.pipeline.checkpoint import CheckpointFile
from segtrack.tracking import TrackerConfig
from segtrack.tracking.config import OVERLAP_PRIORITIES

DEFAULT_THRESHOLDS: tuple[float, ...] = (0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.94, 0.97, 0.99)
DEFAULT_DISTANCES: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0)
TUNED_CLASSES: tuple[int, ...] = (CAR, PEDESTRIAN)


@dataclass
class TuneResult:
    """The tuned config and every evaluated candidate.

    ``trials``: one dict per tracker run: ``class``, ``option`` (``score_threshold`` or
    ``max_embedding_distance``), ``value``, and that class's ``sMOTSA``, ``MOTSA``, ``MOTSP``,
    ``IDS``, ``TP``, ``FP``, ``FN``; for ``option`` ``overlap_priority``, ``class`` is ``all``,
    the ratios are the classes' means and the counts their sums.
    ``before``/``after``: per-class sMOTSA of the base config and of the tuned one.
    """

    config: TrackerConfig
    trials: list[dict[str, Any]] = field(default_factory=list)
    before: dict[str, float] = field(default_factory=dict)
    after: dict[str, float] = field(default_factory=dict)
    frames: int = 0

    def to_dict(self) -> dict[str, Any]:
        """Plain types (the ``--json`` / ``tune.json`` layout)."""
        return {"before": self.before, "after": self.after, "frames": self.frames, "trials": self.trials,
                "config": self.config.to_dict()}


def collect_detections(
    network: NetworkSource,
    root: str | os.PathLike,
    seqmap: str | os.PathLike | None = None,
    stream: StreamOptions = StreamOptions(),
    *,
    min_score: float = 0.0,
    max_frames: int | None = None,
) -> DetectionCollector:
    """Network detections of every frame of the dataset ``root`` (sequences of ``seqmap``).

    ``network`` is a checkpoint (:class:`~segtrack.pipeline.checkpoint.CheckpointFile`) or a
    network in memory (:class:`~segtrack.pipeline.LoadedNetwork`).
    The frames stream as in ``segtrack track`` (:func:`segtrack.pipeline.stream_detections`) with
    ``stream``'s options, whose ``None`` values come from what the checkpoint recorded (see
    :class:`segtrack.pipeline.StreamOptions`). Detections below ``min_score`` are dropped (in the
    network already: no mask is pasted or resized for them).
    """
    loaded = network.load()
    stream.check()
    settings = stream.settings(loaded)
    net = loaded.module.to(stream.device).eval()
    collector = DetectionCollector()
    sources = open_sources(root, seqmap, max_frames)
    if not sources:
        raise ValueError(f"{root}: no sequences to tune on")
    for src in sources:
        for frame, dets in stream_detections(net, loaded.config, src, settings.window, settings.keep, settings.offset,
                                             stream.device, stream.half, stream.input_size, settings.mask_threshold,
                                             min_score=min_score):
            collector.add(src.name, frame.index, CompactDetections.from_frame(dets, min_score=min_score))
    return collector


def _with(config: TrackerConfig, class_id: int, option: str, value: float) -> TrackerConfig:
    out = copy.deepcopy(config)
    setattr(out.classes[class_id], option, float(value))
    out.validate()
    return out


def _class_metrics(report: dict[str, Any], class_id: int) -> dict[str, Any]:
    per_class = report.get(CLASS_NAMES[class_id], {})
    return {k: per_class.get(k) for k in ("sMOTSA", "MOTSA", "MOTSP", "IDS", "TP", "FP", "FN")}


def _score(metrics: dict[str, Any]) -> float:
    return float(metrics["sMOTSA"]) if metrics.get("sMOTSA") is not None else -math.inf


def _all_classes_metrics(report: dict[str, Any]) -> dict[str, Any]:
    """Both classes at once: mean sMOTSA / MOTSA / MOTSP, summed counts (None if a class has none)."""
    per_class = [_class_metrics(report, c) for c in TUNED_CLASSES]
    out: dict[str, Any] = {}
    for key in ("sMOTSA", "MOTSA", "MOTSP", "IDS", "TP", "FP", "FN"):
        values = [m[key] for m in per_class]
        if any(v is None for v in values):
            out[key] = None
        else:
            out[key] = sum(values) / len(values) if key in ("sMOTSA", "MOTSA", "MOTSP") else sum(values)
    return out


def check_candidates(
    thresholds: Sequence[float],
    distances: Sequence[float],
    overlap_priorities: Sequence[str],
    low_thresholds: Sequence[float] = (),
) -> None:
    """Raise ``ValueError`` naming the first candidate value that no tracker config could take."""
    for name, values, low, high in (("thresholds", thresholds, 0.0, 1.0), ("low_thresholds", low_thresholds, 0.0, 1.0),
                                    ("distances", distances, 0.0, math.inf)):
        for v in values:
            if not (isinstance(v, (int, float)) and low <= float(v) <= high and (name == "thresholds" or v > 0)):
                raise ValueError(f"tune_tracker: {name} must be numbers in [{low}, {high}], got {v!r}")
    for v in overlap_priorities:
        if v not in OVERLAP_PRIORITIES:
            raise ValueError(f"tune_tracker: overlap_priorities must be some of {list(OVERLAP_PRIORITIES)}, got {v!r}")


def tune_tracker(
    collector: DetectionCollector,
    root: str | os.PathLike,
    base: TrackerConfig,
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
    distances: Sequence[float] = DEFAULT_DISTANCES,
    iou_rule: str = "trackeval",
    overlap_priorities: Sequence[str] = (),
    low_thresholds: Sequence[float] = (),
) -> TuneResult:
    """Pick each class's ``score_threshold`` (from ``thresholds``), then ``low_score_threshold``
    (ByteTrack's second association, from ``low_thresholds``: only values below the class's
    chosen score threshold are tried; empty = keep the base value), then ``max_embedding_distance``
    (from ``distances``; empty = keep the base value) by sMOTSA on the collected sequences, then
    ``overlap_priority`` (from ``overlap_priorities``, e.g. ``("score", "nearest")``; empty = keep
    the base value) by the mean sMOTSA of both classes."""
    if len(collector) == 0:
        raise ValueError("tune_tracker: no detections collected (no frames in the sequences?)")
    check_candidates(thresholds, distances, overlap_priorities, low_thresholds)
    missing = [CLASS_NAMES[c] for c in TUNED_CLASSES if c not in base.classes]
    if missing:
        raise ValueError(f"tune_tracker: the base tracker config does not track {missing}")
    # The same config comes up more than once (the base, each loop's winner, the result): track
    # and score each distinct config once.
    reports: dict[str, dict[str, Any]] = {}

    def report_of(cfg: TrackerConfig) -> dict[str, Any]:
        key = cfg.to_yaml()
        if key not in reports:
            reports[key] = track_and_evaluate(collector, root, cfg, iou_rule)[0]
        return reports[key]

    config = copy.deepcopy(base)
    base_report = report_of(config)
    result = TuneResult(config=config, frames=len(collector))
    result.before = {CLASS_NAMES[c]: float(_class_metrics(base_report, c)["sMOTSA"] or 0.0) for c in TUNED_CLASSES}
    options = (("score_threshold", thresholds), ("low_score_threshold", low_thresholds),
               ("max_embedding_distance", distances))
    for option, values in options:
        for class_id in TUNED_CLASSES:
            if option == "low_score_threshold":  # at or above the score threshold it is off: skip
                values = [v for v in low_thresholds if v < config.classes[class_id].score_threshold]
            if not values:
                continue
            # The current value stays unless a candidate scores strictly better.
            current = report_of(config)
            best_value = getattr(config.classes[class_id], option)
            best_score = _score(_class_metrics(current, class_id))
            for value in values:
                trial = _with(config, class_id, option, value)
                report = report_of(trial)
                metrics = _class_metrics(report, class_id)
                result.trials.append({"class": CLASS_NAMES[class_id], "option": option, "value": float(value), **metrics})
                if _score(metrics) > best_score:
                    best_value, best_score = value, _score(metrics)
            config = _with(config, class_id, option, best_value)
    if overlap_priorities:
        best_value = config.overlap_priority
        best_score = _score(_all_classes_metrics(report_of(config)))
        for value in overlap_priorities:
            trial = copy.deepcopy(config)
            trial.overlap_priority = value
            metrics = _all_classes_metrics(report_of(trial))
            result.trials.append({"class": "all", "option": "overlap_priority", "value": value, **metrics})
            if _score(metrics) > best_score:
                best_value, best_score = value, _score(metrics)
        config = copy.deepcopy(config)
        config.overlap_priority = best_value
    result.config = config
    final = report_of(config)
    result.after = {CLASS_NAMES[c]: float(_class_metrics(final, c)["sMOTSA"] or 0.0) for c in TUNED_CLASSES}
    return result


def tune_checkpoint(
    checkpoint: str | os.PathLike,
    root: str | os.PathLike,
    seqmap: str | os.PathLike | None = None,
    tracker_config: TrackerConfigLike = None,
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
    distances: Sequence[float] = DEFAULT_DISTANCES,
    stream: StreamOptions = StreamOptions(),
    max_frames: int | None = None,
    iou_rule: str = "trackeval",
    overlap_priorities: Sequence[str] = (),
    low_thresholds: Sequence[float] = (),
) -> TuneResult:
    """:func:`collect_detections` + :func:`tune_tracker`; the base tracker is ``tracker_config``
    (a ``TrackerConfig``, dict or YAML path) or else the one stored in the checkpoint."""
    check_candidates(thresholds, distances, overlap_priorities, low_thresholds)  # before the network pass
    network = CheckpointFile(checkpoint).load()
    base = resolve_tracker_config(tracker_config, network.recorded_tracker)
    # Keep every detection any trial (or the base config) could use.
    floors = list(thresholds) + list(low_thresholds) + [score_floor(base)]
    collector = collect_detections(network, root, seqmap, stream, min_score=min(floors), max_frames=max_frames)
    return tune_tracker(collector, root, base, thresholds, distances, iou_rule, overlap_priorities, low_thresholds)
