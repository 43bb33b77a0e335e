"""One track and its life cycle: tentative -> confirmed -> deleted.

A new track is tentative; it is confirmed after ``n_init`` consecutive matched frames (at once
with ``n_init = 1``, Track R-CNN's behaviour). A tentative track that misses a frame is deleted;
a confirmed track is deleted once it has gone unmatched for more than ``keep_alive`` frames.
"""

from __future__ import annotations

import enum

import numpy as np

from segtrack.tracking.kalman_filter import KalmanFilter, xyxy_to_xyah
from segtrack.tracking.masks import MaskCrop


class TrackState(enum.Enum):
    TENTATIVE = 1
    CONFIRMED = 2
    DELETED = 3


class Track:
    """State of one tracked object.

    ``embedding`` is ``float32 [D]``, ``mask`` the last matched mask (a :class:`MaskCrop`, shared
    with the detection it came from: crops are never changed in place), ``box`` the
    last matched box ``float32 [4]`` (x1y1x2y2); ``mean [8]`` / ``covariance [8, 8]`` are the Kalman
    state in (cx, cy, a, h, velocities) when a filter is used, else ``None``.
    """

    def __init__(
        self,
        track_id: int,
        class_id: int,
        embedding: np.ndarray,
        mask: MaskCrop,
        box: np.ndarray,
        score: float,
        n_init: int,
        keep_alive: int,
        kalman: KalmanFilter | None = None,
    ) -> None:
        self.track_id = track_id
        self.class_id = class_id
        self.embedding = np.asarray(embedding, dtype=np.float32).copy()
        self.mask = mask
        self.box = np.asarray(box, dtype=np.float32)
        self.score = float(score)
        self.n_init = n_init
        self.keep_alive = keep_alive
        self.hits = 1  # consecutive matched frames while tentative; total matches afterwards
        self.age = 1
        self.time_since_update = 0
        self.state = TrackState.CONFIRMED if n_init <= 1 else TrackState.TENTATIVE
        self.mean: np.ndarray | None = None
        self.covariance: np.ndarray | None = None
        if kalman is not None:
            self.mean, self.covariance = kalman.initiate(xyxy_to_xyah(self.box))

    @property
    def is_tentative(self) -> bool:
        return self.state is TrackState.TENTATIVE

    @property
    def is_confirmed(self) -> bool:
        return self.state is TrackState.CONFIRMED

    @property
    def is_deleted(self) -> bool:
        return self.state is TrackState.DELETED

    def predict(self, kalman: KalmanFilter | None, predicted: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Advance one frame (before matching): age and time since update grow by one.

        ``predicted``: this track's ``(mean, covariance)`` already predicted by the caller (the
        tracker predicts all tracks in one :meth:`KalmanFilter.predict_many`)."""
        if predicted is not None:
            self.mean, self.covariance = predicted
        elif kalman is not None and self.mean is not None and self.covariance is not None:
            self.mean, self.covariance = kalman.predict(self.mean, self.covariance)
        self.age += 1
        self.time_since_update += 1

    def update(
        self,
        embedding: np.ndarray,
        mask: MaskCrop,
        box: np.ndarray,
        score: float,
        embedding_update: str,
        ema_momentum: float,
        kalman: KalmanFilter | None,
    ) -> None:
        """Take over a matched detection; confirm after ``n_init`` consecutive hits. With
        ``kalman=None`` the filter state is left to the caller (the tracker corrects all matched
        tracks in one :meth:`KalmanFilter.update_many`)."""
        embedding = np.asarray(embedding, dtype=np.float32)
        if embedding_update == "ema":
            self.embedding = (ema_momentum * self.embedding + (1.0 - ema_momentum) * embedding).astype(np.float32)
        else:
            self.embedding = embedding.copy()
        self.mask = mask
        self.box = np.asarray(box, dtype=np.float32)
        self.score = float(score)
        if kalman is not None and self.mean is not None and self.covariance is not None:
            self.mean, self.covariance = kalman.update(self.mean, self.covariance, xyxy_to_xyah(self.box), score)
        self.hits += 1
        self.time_since_update = 0
        if self.is_tentative and self.hits >= self.n_init:
            self.state = TrackState.CONFIRMED

    def mark_missed(self) -> None:
        """No detection this frame: a tentative track dies, a confirmed one after ``keep_alive``."""
        if self.is_tentative or self.time_since_update > self.keep_alive:
            self.state = TrackState.DELETED

    def __repr__(self) -> str:
        return (
            f"Track(id={self.track_id}, class={self.class_id}, state={self.state.name}, hits={self.hits}, "
            f"time_since_update={self.time_since_update})"
        )
