"""The tracker: per class, match detections to tracks, then update, age and start tracks.

One :class:`Tracker` tracks one sequence; call :meth:`Tracker.reset` (or make a new tracker)
before the next. Ids come from the instance: they start at 1, are shared by all classes (so
they are unique within a frame whatever the class), are never reused and skip 10000 (the
KITTI MOTS ignore id).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from segtrack.data.mots_objects import IGNORE_ID
from segtrack.tracking.config import ClassTrackerConfig, TrackerConfig
from segtrack.tracking.detections import FrameDetections
from segtrack.tracking.kalman_filter import KalmanFilter, xyxy_to_xyah
from segtrack.tracking.matching import (
    AssignmentResult,
    combined_cost,
    crop_iou,
    embedding_distance,
    matching_cascade,
    min_cost_matching,
)
from segtrack.tracking.output import TrackedObject, make_disjoint_crops
from segtrack.tracking.track import Track

# combined_cost() normalises every admissible cost into [0, 1]; gated pairs are inf.
MAX_COST = 1.0


class Tracker:
    """Online multi-object tracker over :class:`FrameDetections`, one frame per :meth:`update`."""

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config if config is not None else TrackerConfig()
        self.config.validate()
        self.kalman: KalmanFilter | None = None
        if self.config.kalman:
            self.kalman = KalmanFilter(
                self.config.std_weight_position,
                self.config.std_weight_velocity,
                self.config.std_weight_aspect,
                nsa=self.config.nsa,
            )
        self.reset()

    def reset(self) -> None:
        """Forget all tracks and restart ids at 1 (a new sequence)."""
        self.tracks: list[Track] = []
        self._next_id = 1
        self.frame_count = 0
        self._image_size: tuple[int, int] | None = None
        self._embedding_dim: int | None = None

    def update(self, detections: FrameDetections) -> list[TrackedObject]:
        """Track one frame; returns the confirmed tracks matched in it, masks made disjoint."""
        self._check_frame(detections)
        self._predict()
        areas = detections.mask_areas()
        for class_id, options in self.config.classes.items():
            dets = self._filter_detections(detections, areas, class_id, options, options.score_threshold)
            track_indices = [i for i, t in enumerate(self.tracks) if t.class_id == class_id]
            matches, unmatched_tracks, unmatched_dets = self._match(track_indices, dets, options)
            self._update_tracks(matches, dets)
            if options.low_score_threshold < options.score_threshold:
                unmatched_tracks = self._continue_with_low_scores(detections, areas, class_id, options, unmatched_tracks)
            for ti in unmatched_tracks:
                self.tracks[ti].mark_missed()
            for di in unmatched_dets:
                self._start_track(dets, di, class_id, options)
        self.tracks = [t for t in self.tracks if not t.is_deleted]
        self.frame_count += 1
        return self._output()

    # -- steps -------------------------------------------------------------------------------

    def _predict(self) -> None:
        if self.kalman is None or not self.tracks:
            for track in self.tracks:
                track.predict(None)
            return
        means, covariances = self.kalman.predict_many(
            np.stack([t.mean for t in self.tracks]), np.stack([t.covariance for t in self.tracks])
        )
        for track, mean, covariance in zip(self.tracks, means, covariances):
            track.predict(self.kalman, (mean, covariance))

    def _check_frame(self, detections: FrameDetections) -> None:
        if not isinstance(detections, FrameDetections):
            raise TypeError(f"Tracker.update expects FrameDetections, got {type(detections).__name__}")
        size = (detections.height, detections.width)
        if self._image_size is None:
            self._image_size = size
        elif size != self._image_size:
            raise ValueError(
                f"Tracker.update: frame {self.frame_count} has size {size}, the sequence so far {self._image_size}; "
                "call reset() between sequences"
            )
        if len(detections):
            if self._embedding_dim is None:
                self._embedding_dim = detections.embedding_dim
            elif detections.embedding_dim != self._embedding_dim:
                raise ValueError(
                    f"Tracker.update: frame {self.frame_count} has {detections.embedding_dim}-d embeddings, "
                    f"earlier frames {self._embedding_dim}-d"
                )

    @staticmethod
    def _filter_detections(
        detections: FrameDetections,
        areas: np.ndarray,
        class_id: int,
        options: ClassTrackerConfig,
        min_score: float,
        below_score: float = float("inf"),
    ) -> FrameDetections:
        """This class's detections scoring in ``[min_score, below_score)`` whose mask (``areas [N]``)
        passes the class's minimum area."""
        scores = detections.scores
        keep = (detections.labels == class_id) & (scores >= min_score) & (scores < below_score) & (areas >= options.min_mask_area)
        return detections.select(keep)

    def _continue_with_low_scores(
        self,
        detections: FrameDetections,
        areas: np.ndarray,
        class_id: int,
        options: ClassTrackerConfig,
        unmatched_tracks: Sequence[int],
    ) -> list[int]:
        """ByteTrack's second association: this class's detections scoring in
        ``[low_score_threshold, score_threshold)`` continue the unmatched tracks seen in the
        previous frame (same cost as the first pass, plus the ``low_score_min_iou`` mask gate).
        Returns the tracks still unmatched; low-scoring detections left over are dropped."""
        candidates = [ti for ti in unmatched_tracks if self.tracks[ti].time_since_update == 1]
        if not candidates:
            return list(unmatched_tracks)
        low = self._filter_detections(detections, areas, class_id, options, options.low_score_threshold, options.score_threshold)
        if len(low) == 0:
            return list(unmatched_tracks)
        min_iou = self.config.low_score_min_iou

        def cost_fn(track_indices: Sequence[int], det_indices: Sequence[int]) -> np.ndarray:
            cost = self._cost(track_indices, low, det_indices, options)
            iou = crop_iou([self.tracks[i].mask for i in track_indices], [low.crops[i] for i in det_indices])
            cost[iou < min_iou] = np.inf
            return cost

        matches, _, _ = min_cost_matching(cost_fn, MAX_COST, candidates, list(range(len(low))))
        self._update_tracks(matches, low)
        matched = {ti for ti, _ in matches}
        return [ti for ti in unmatched_tracks if ti not in matched]

    def _match(self, track_indices: Sequence[int], dets: FrameDetections, options: ClassTrackerConfig) -> AssignmentResult:
        def cost_fn(tracks: Sequence[int], det_indices: Sequence[int]) -> np.ndarray:
            return self._cost(tracks, dets, det_indices, options)

        all_dets = list(range(len(dets)))
        if self.config.matching == "cascade":
            time_since_update = [t.time_since_update for t in self.tracks]
            return matching_cascade(cost_fn, MAX_COST, time_since_update, list(track_indices), all_dets)
        return min_cost_matching(cost_fn, MAX_COST, list(track_indices), all_dets)

    def _cost(self, track_indices: Sequence[int], dets: FrameDetections, det_indices: Sequence[int], options: ClassTrackerConfig) -> np.ndarray:
        """Cost ``[len(track_indices), len(det_indices)]`` (see :func:`matching.combined_cost`)."""
        tracks = [self.tracks[i] for i in track_indices]
        det_idx = np.asarray(det_indices, dtype=np.int64)
        appearance = embedding_distance(np.stack([t.embedding for t in tracks]), dets.embeddings[det_idx])
        motion = None
        if self.kalman is not None:
            measurements = xyxy_to_xyah(dets.boxes[det_idx])
            motion = self.kalman.gating_distances(np.stack([t.mean for t in tracks]), np.stack([t.covariance for t in tracks]), measurements)
        iou = None
        if self.config.mask_iou_weight > 0.0:
            iou = crop_iou([t.mask for t in tracks], [dets.crops[i] for i in det_indices])
        return combined_cost(
            appearance,
            options.max_embedding_distance,
            motion=motion,
            gating_threshold=self.config.gating_threshold,
            motion_weight=self.config.motion_weight,
            iou=iou,
            iou_weight=self.config.mask_iou_weight,
        )

    def _update_tracks(self, matches: Sequence[tuple[int, int]], dets: FrameDetections) -> None:
        """Each matched track takes over its detection; the Kalman corrections of all of them
        run as one :meth:`KalmanFilter.update_many` (the same numbers as one update per track)."""
        if not matches:
            return
        tracks = [self.tracks[ti] for ti, _ in matches]
        index = np.array([di for _, di in matches], dtype=np.int64)
        for track, di in zip(tracks, index.tolist()):
            track.update(
                dets.embeddings[di],
                dets.crops[di],
                dets.boxes[di],
                float(dets.scores[di]),
                self.config.embedding_update,
                self.config.ema_momentum,
                None,
            )
        if self.kalman is not None:
            means, covariances = self.kalman.update_many(
                np.stack([t.mean for t in tracks]),
                np.stack([t.covariance for t in tracks]),
                xyxy_to_xyah(dets.boxes[index]),
                dets.scores[index],
            )
            for track, mean, covariance in zip(tracks, means, covariances):
                track.mean, track.covariance = mean, covariance

    def _start_track(self, dets: FrameDetections, index: int, class_id: int, options: ClassTrackerConfig) -> None:
        track = Track(
            track_id=self._new_id(),
            class_id=class_id,
            embedding=dets.embeddings[index],
            mask=dets.crops[index],
            box=dets.boxes[index],
            score=float(dets.scores[index]),
            n_init=self.config.n_init,
            keep_alive=options.keep_alive,
            kalman=self.kalman,
        )
        self.tracks.append(track)

    def _new_id(self) -> int:
        if self._next_id == IGNORE_ID:  # 10000 means "ignore region" to the evaluators
            self._next_id += 1
        track_id = self._next_id
        self._next_id += 1
        return track_id

    def _output(self) -> list[TrackedObject]:
        """Confirmed tracks matched this frame; overlaps go to the higher score (or, with
        ``overlap_priority: nearest``, to the box reaching lowest in the frame), then the per-class
        minimum area applies again (overlap removal can shrink a mask)."""
        live = [t for t in self.tracks if t.is_confirmed and t.time_since_update == 0]
        if not live:
            return []
        if self.config.overlap_priority == "nearest":
            priority = np.array([t.box[3] for t in live], dtype=np.float64)
        else:
            priority = np.array([t.score for t in live])
        masks = make_disjoint_crops([t.mask for t in live], priority)
        out: list[TrackedObject] = []
        for track, mask in zip(live, masks):
            area = mask.area
            if area == 0 or area < self.config.classes[track.class_id].min_mask_area:
                continue
            out.append(TrackedObject(track.track_id, track.class_id, track.score, mask, track.box.copy()))
        return out

