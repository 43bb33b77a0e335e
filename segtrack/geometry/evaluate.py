"""Score the distance estimators on ground-truth masks against the KITTI 3D labels.

KITTI MOTS masks link to the KITTI tracking labels by ``object_id = class * 1000 + track_id``:
each linked mask is measured together with the other masks of its frame, every estimator
(:data:`segtrack.geometry.distance.ESTIMATORS`, and the configured one smoothed along its track)
gives a depth, and the label's ``Z`` (the bottom centre of the 3D box) is the truth. Relative
error ``|z - Z| / Z``; an estimator that gives no depth for an object counts as error 1.0 (so no
estimator looks better by abstaining).
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pycocotools import mask as mask_utils

from segtrack.data import CAR, PEDESTRIAN, MotsSequence, read_mots_txt
from segtrack.geometry.config import GeometryConfig
from segtrack.geometry.distance import ESTIMATORS, estimate_distance
from segtrack.geometry.measure import measure_masks
from segtrack.geometry.sequence import SequenceGeometry, load_sequence_geometry
from segtrack.geometry.smoothing import TrackSmoother

CLASS_OF_ID = {CAR: "car", PEDESTRIAN: "pedestrian"}
#: Distance bins of the report (metres, lower bound inclusive).
BINS = ((0.0, 10.0, "0-10"), (10.0, 20.0, "10-20"), (20.0, 40.0, "20-40"), (40.0, math.inf, "40+"))
#: Objects at or beyond this depth are left out of the headline numbers.
MAX_DEPTH = 40.0
SMOOTHED_SUFFIX = "_smoothed"


@dataclass(frozen=True)
class DistanceRecord:
    """One linked mask: sequence, frame, MOTS object id, class name, true depth, estimates."""

    sequence: str
    frame: int
    obj_id: int
    class_name: str
    true_z: float
    true_x: float
    lateral_per_depth: float  # (u - cx) / fx of the mask's centre column: x = lateral_per_depth * z
    estimates: dict[str, float]
    reliable: dict[str, bool]


def _decode(rles: list[dict]) -> np.ndarray:
    with warnings.catch_warnings():
        # pycocotools under NumPy 2 warns about copy=False on every decode; it is noise.
        warnings.filterwarnings("ignore", message="__array__ implementation", category=DeprecationWarning)
        return np.moveaxis(mask_utils.decode(rles), 2, 0).astype(bool)


def distance_records(mots: MotsSequence, geometry: SequenceGeometry, config: GeometryConfig) -> list[DistanceRecord]:
    """Every car and pedestrian mask of ``mots`` with a label line, with all estimates."""
    smoother = TrackSmoother(config.smoothing)
    records: list[DistanceRecord] = []
    camera = geometry.camera
    smoothed_name = config.estimator + SMOOTHED_SUFFIX
    for frame in sorted(mots.frames):
        objects = [o for o in mots.frames[frame] if o.class_id in CLASS_OF_ID]
        if not objects:
            continue
        masks = _decode([o.rle_dict for o in objects])
        measurements = measure_masks(masks)
        for obj, m in zip(objects, measurements):
            label = geometry.labels.get((frame, obj.obj_id % 1000))
            class_name = CLASS_OF_ID[obj.class_id]
            prior = config.classes[class_name]
            estimates: dict[str, float] = {}
            reliable: dict[str, bool] = {}
            for name in ESTIMATORS:
                est = estimate_distance(name, m, camera, prior, config.camera_height)
                estimates[name], reliable[name] = est.z, est.reliable
            z, _ = smoother.update(obj.obj_id, frame, estimates[config.estimator], reliable[config.estimator])
            estimates[smoothed_name], reliable[smoothed_name] = z, reliable[config.estimator]
            if label is None:
                continue
            records.append(
                DistanceRecord(
                    sequence=mots.name,
                    frame=frame,
                    obj_id=obj.obj_id,
                    class_name=class_name,
                    true_z=label.location[2],
                    true_x=label.location[0],
                    lateral_per_depth=(m.u_center - camera.cx) / camera.fx,
                    estimates=estimates,
                    reliable=reliable,
                )
            )
    return records


def _errors(records: list[DistanceRecord], name: str) -> np.ndarray:
    est = np.array([r.estimates[name] for r in records], dtype=np.float64)
    true = np.array([r.true_z for r in records], dtype=np.float64)
    err = np.abs(est - true) / true
    return np.where(np.isfinite(err), err, 1.0)


def _stats(errors: np.ndarray) -> dict:
    if errors.size == 0:
        return {"median_rel_error": None, "p90_rel_error": None, "count": 0}
    return {
        "median_rel_error": round(float(np.median(errors)), 5),
        "p90_rel_error": round(float(np.percentile(errors, 90)), 5),
        "count": int(errors.size),
    }


def summarize_distances(records: list[DistanceRecord], default: str) -> dict:
    """The report: ``{"default": NAME, "estimators": {NAME: {class: {median_rel_error,
    p90_rel_error, count, bins}}}}``; the class numbers cover objects closer than
    :data:`MAX_DEPTH`, ``bins`` every distance bin (``40+`` included)."""
    names = list(records[0].estimates) if records else list(ESTIMATORS)
    out: dict = {"default": default, "estimators": {}}
    for name in names:
        per_class: dict = {}
        for class_name in ("car", "pedestrian"):
            rows = [r for r in records if r.class_name == class_name]
            depth = np.array([r.true_z for r in rows], dtype=np.float64)
            errors = _errors(rows, name) if rows else np.zeros(0)
            entry = _stats(errors[depth < MAX_DEPTH])
            entry["bins"] = {label: _stats(errors[(depth >= lo) & (depth < hi)]) for lo, hi, label in BINS}
            per_class[class_name] = entry
        out["estimators"][name] = per_class
    return out


def evaluate_distances(
    annotations: str | os.PathLike, kitti_tracking: str | os.PathLike, sequences: list[str], config: GeometryConfig
) -> tuple[dict, list[DistanceRecord]]:
    """Distance report over ``sequences`` (KITTI MOTS ``<annotations>/<seq>.txt`` or a dataset
    root with ``instances_txt/``) and the records it summarises."""
    folder = Path(annotations)
    if (folder / "instances_txt").is_dir():
        folder = folder / "instances_txt"
    records: list[DistanceRecord] = []
    for name in sequences:
        mots = read_mots_txt(folder / f"{name}.txt", validate=False)
        records.extend(distance_records(mots, load_sequence_geometry(kitti_tracking, name), config))
    return summarize_distances(records, config.estimator + (SMOOTHED_SUFFIX if config.smooth else "")), records


def format_distance_table(report: dict) -> str:
    """The distance report as a text table: one row per estimator and class, one column per bin."""
    bins = [label for _, _, label in BINS]
    head = f"{'estimator':<16} {'class':<11} {'median<40':>9} {'p90<40':>7} {'n<40':>6}  " + "  ".join(f"{b:>12}" for b in bins)
    lines = [f"median (p90) relative depth error vs the KITTI label Z; default: {report['default']}", head]
    for name, per_class in report["estimators"].items():
        for class_name, entry in per_class.items():
            cells = []
            for b in bins:
                s = entry["bins"][b]
                cells.append(f"{'-':>12}" if not s["count"] else f"{s['median_rel_error']:>5.3f} ({s['p90_rel_error']:.2f})")
            med = "-" if entry["median_rel_error"] is None else f"{entry['median_rel_error']:.4f}"
            p90 = "-" if entry["p90_rel_error"] is None else f"{entry['p90_rel_error']:.3f}"
            lines.append(f"{name:<16} {class_name:<11} {med:>9} {p90:>7} {entry['count']:>6}  " + "  ".join(cells))
    return "\n".join(lines)
