"""Tracker: per-class Hungarian matching of association vectors, track life cycle, disjoint masks.

NumPy/SciPy only (no torch). See ``docs/architecture.md`` ("Tracker") for the contract.
"""

from segtrack.tracking.config import CHI2_95_4DOF, ClassTrackerConfig, TrackerConfig, TrackerConfigError
from segtrack.tracking.detections import FrameDetections
from segtrack.tracking.kalman_filter import KalmanFilter, xyah_to_xyxy, xyxy_to_xyah
from segtrack.tracking.matching import (
    combined_cost,
    embedding_distance,
    linear_assignment,
    mask_boxes,
    mask_iou,
    matching_cascade,
    min_cost_matching,
)
from segtrack.tracking.output import TrackedObject, make_disjoint, tracked_to_mots
from segtrack.tracking.track import Track, TrackState
from segtrack.tracking.tracker import Tracker

__all__ = [
    "CHI2_95_4DOF",
    "ClassTrackerConfig",
    "FrameDetections",
    "KalmanFilter",
    "Track",
    "TrackState",
    "TrackedObject",
    "Tracker",
    "TrackerConfig",
    "TrackerConfigError",
    "combined_cost",
    "embedding_distance",
    "linear_assignment",
    "make_disjoint",
    "mask_boxes",
    "mask_iou",
    "matching_cascade",
    "min_cost_matching",
    "tracked_to_mots",
    "xyah_to_xyxy",
    "xyxy_to_xyah",
]
