"""Warnings driven by estimated distances, scored against the same rules applied to the labels.

For every KITTI MOTS track linked to the 3D labels, two streams of positions go through the same
3D filter, with the same monocular measurement noise (so the two differ only by their positions) (:class:`segtrack.geometry.track3d.TrackLifter`, camera frame, so velocities are
relative to the ego car) and the same rules (:class:`segtrack.geometry.behaviour.BehaviourAnalyzer`):
the labels' ``(X, Z)`` (ground truth) and the estimated depth with its lateral offset (the
configured estimator, smoothed along the track). An estimated event counts as correct when a
ground-truth event of the same track and kind overlaps it, each widened by ``tolerance`` frames.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from segtrack.geometry.behaviour import KINDS, BehaviourAnalyzer, DriverWarning, warning_events
from segtrack.geometry.config import GeometryConfig
from segtrack.geometry.evaluate import SMOOTHED_SUFFIX, DistanceRecord
from segtrack.geometry.track3d import TrackLifter, measurement_cov

#: Frames (0.5 s at KITTI's 10 fps) an estimated event may start early or end late and still match.
TOLERANCE = 5


def sequence_warnings(records: list[DistanceRecord], config: GeometryConfig, estimated: bool) -> list[DriverWarning]:
    """Warnings of one sequence's records (in frame order), from estimates or from the labels."""
    name = config.estimator + (SMOOTHED_SUFFIX if config.smooth else "")
    lifter = TrackLifter(dataclasses.replace(config.tracking, acceleration_sigma=config.warnings.acceleration_sigma))
    analyzer = BehaviourAnalyzer(config.warnings)
    out: list[DriverWarning] = []
    for r in sorted(records, key=lambda r: (r.frame, r.obj_id)):
        if estimated:
            z = r.estimates[name]
            if not np.isfinite(z):
                continue
            point = np.array([r.lateral_per_depth * z, 0.0, z])
        else:
            point = np.array([r.true_x, 0.0, r.true_z])
        position, velocity = lifter.update(r.frame, r.obj_id, point, measurement_cov(point, config.tracking))
        out.extend(analyzer.update(r.frame, r.obj_id, r.class_name, float(position[0]), float(position[2]), float(velocity[0]), float(velocity[2])))
    return out


def _overlaps(a: tuple[int, int], b: tuple[int, int], tolerance: int) -> bool:
    return a[0] - tolerance <= b[1] and b[0] - tolerance <= a[1]


def score_warnings(records: list[DistanceRecord], config: GeometryConfig, tolerance: int = TOLERANCE) -> dict:
    """``{KIND: {"precision", "recall", "events", "estimated_events"}}`` over the records'
    sequences (``events``: ground-truth events)."""
    counts = {k: {"tp_est": 0, "est": 0, "tp_gt": 0, "gt": 0} for k in KINDS}
    for seq in sorted({r.sequence for r in records}):
        rows = [r for r in records if r.sequence == seq]
        gap = config.warnings.merge_gap
        gt = warning_events(sequence_warnings(rows, config, estimated=False), gap)
        est = warning_events(sequence_warnings(rows, config, estimated=True), gap)
        for kind in KINDS:
            c = counts[kind]
            for (tid, k), runs in gt.items():
                if k != kind:
                    continue
                others = est.get((tid, k), [])
                c["gt"] += len(runs)
                c["tp_gt"] += sum(any(_overlaps(g, e, tolerance) for e in others) for g in runs)
            for (tid, k), runs in est.items():
                if k != kind:
                    continue
                others = gt.get((tid, k), [])
                c["est"] += len(runs)
                c["tp_est"] += sum(any(_overlaps(e, g, tolerance) for g in others) for e in runs)
    return {
        kind: {
            "precision": round(c["tp_est"] / c["est"], 4) if c["est"] else None,
            "recall": round(c["tp_gt"] / c["gt"], 4) if c["gt"] else None,
            "events": c["gt"],
            "estimated_events": c["est"],
        }
        for kind, c in counts.items()
    }
