"""Tracker: per-class Hungarian matching of association vectors, track life cycle, disjoint masks.

Masks travel as box crops (:class:`MaskCrop`), never as frame arrays, from the detections to
the txt output.

NumPy/SciPy only (no torch). See ``docs/architecture.md`` ("Tracker") for the contract.
"""

from segtrack.tracking.config import CHI2_95_4DOF, ClassTrackerConfig, TrackerConfig, TrackerConfigError
from segtrack.tracking.detections import FrameDetections
from segtrack.tracking.kalman_filter import KalmanFilter, xyah_to_xyxy, xyxy_to_xyah
from segtrack.tracking.masks import MaskCrop, crops_from_masks, decode_rle, encode_crop, overlapping_pairs, stack_masks
from segtrack.tracking.matching import (
    combined_cost,
    crop_iou,
    embedding_distance,
    linear_assignment,
    mask_boxes,
    mask_iou,
    matching_cascade,
    min_cost_matching,
)
from segtrack.tracking.output import TrackedObject, make_disjoint, make_disjoint_crops, object_crop, tracked_to_mots
from segtrack.tracking.track import Track, TrackState
from segtrack.tracking.tracker import Tracker

__all__ = [
    "CHI2_95_4DOF",
    "ClassTrackerConfig",
    "FrameDetections",
    "KalmanFilter",
    "MaskCrop",
    "Track",
    "TrackState",
    "TrackedObject",
    "Tracker",
    "TrackerConfig",
    "TrackerConfigError",
    "combined_cost",
    "crop_iou",
    "crops_from_masks",
    "decode_rle",
    "embedding_distance",
    "encode_crop",
    "linear_assignment",
    "make_disjoint",
    "make_disjoint_crops",
    "mask_boxes",
    "mask_iou",
    "matching_cascade",
    "min_cost_matching",
    "object_crop",
    "overlapping_pairs",
    "stack_masks",
    "tracked_to_mots",
    "xyah_to_xyxy",
    "xyxy_to_xyah",
]
