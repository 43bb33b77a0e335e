"""3D multi-object tracking: Hungarian matching on 3D distance, births and deaths (AB3DMOT's loop).

Per frame (:meth:`Tracker3D.update`): every track's motion model predicts to the frame; per
class, detections and predictions are matched by ``scipy.optimize.linear_sum_assignment`` on
their Euclidean distance, pairs farther apart than the gate (``gate_distance + gate_per_metre *
range``, range = the detection's distance from the camera, since monocular error grows with it)
left unmatched; matched tracks are updated, unmatched detections start tentative tracks, tracks
unmatched for more than ``max_age`` frames die. A track is reported in the frames where it was
matched once it has ``min_hits`` matches (in the first ``min_hits`` frames of a sequence, at once).

The tracker runs in any fixed frame: world coordinates from the ego poses (ego-motion
compensated: parked cars stand still) or each frame's camera coordinates (the ego car's motion
then shows up as the objects' motion). :class:`TrackLifter` is the other setting: the 2D tracker
has already linked the masks, and each 2D track only gets its own 3D filter.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Union

import numpy as np
from scipy.optimize import linear_sum_assignment

from segtrack.geometry.motion3d import KalmanMotion, ParticleMotion

Motion = Union[KalmanMotion, ParticleMotion]
FILTERS = ("kalman", "particle")
_UNMATCHED = 1e9


@dataclass(frozen=True)
class Track3DConfig:
    filter: str = "kalman"
    acceleration_sigma: float = 3.0
    gate_distance: float = 2.0
    gate_per_metre: float = 0.1
    min_hits: int = 3
    max_age: int = 2
    num_particles: int = 300
    seed: int = 0
    fps: float = 10.0
    noise_base: float = 0.2
    noise_along_ray: float = 0.05
    noise_across_ray: float = 0.01

    def __post_init__(self) -> None:
        if self.filter not in FILTERS:
            raise ValueError(f"filter: expected one of {', '.join(FILTERS)}, got {self.filter!r}")
        if self.fps <= 0:
            raise ValueError(f"fps: expected a positive frame rate, got {self.fps}")
        if self.min_hits < 1:
            raise ValueError(f"min_hits: expected at least 1, got {self.min_hits}")


def build_motion(config: Track3DConfig) -> Motion:
    if config.filter == "particle":
        return ParticleMotion(config.acceleration_sigma, config.num_particles, config.seed)
    return KalmanMotion(config.acceleration_sigma)


def measurement_cov(camera_point: np.ndarray, config: Track3DConfig, rotation: np.ndarray | None = None) -> np.ndarray:
    """``[3, 3]`` covariance of a monocular 3D position at ``camera_point`` (camera frame): spread
    ``noise_base + noise_along_ray * range`` along the viewing ray and ``noise_base +
    noise_across_ray * range`` across it, rotated into the tracker's frame by ``rotation``."""
    rng = float(np.linalg.norm(camera_point))
    ray = camera_point / max(rng, 1e-9)
    along = (config.noise_base + config.noise_along_ray * rng) ** 2
    across = (config.noise_base + config.noise_across_ray * rng) ** 2
    cov = across * np.eye(3) + (along - across) * np.outer(ray, ray)
    return cov if rotation is None else rotation @ cov @ rotation.T


@dataclass(frozen=True)
class Detection3D:
    """A 3D position (tracker frame), its covariance, class and distance from the camera."""

    position: np.ndarray
    cov: np.ndarray
    class_name: str
    range: float


@dataclass
class Track3D:
    track_id: int
    class_name: str
    state: object
    hits: int = 1
    time_since_update: int = 0
    last_frame: int = 0


@dataclass(frozen=True)
class TrackOutput:
    track_id: int
    class_name: str
    position: np.ndarray
    velocity: np.ndarray


@dataclass
class Tracker3D:
    """Tracks of one sequence; ids start at 1 and come from this instance."""

    config: Track3DConfig = field(default_factory=Track3DConfig)

    def __post_init__(self) -> None:
        self.motion = build_motion(self.config)
        self.tracks: list[Track3D] = []
        self.next_id = 1
        self.frames_seen = 0

    def update(self, frame: int, detections: list[Detection3D]) -> list[TrackOutput]:
        cfg, motion = self.config, self.motion
        self.frames_seen += 1
        for track in self.tracks:
            dt = (frame - track.last_frame) / cfg.fps
            track.state = motion.predict(track.state, dt)
            track.last_frame = frame
        matched_tracks: set[int] = set()
        matched_dets: set[int] = set()
        for class_name in sorted({d.class_name for d in detections} | {t.class_name for t in self.tracks}):
            t_idx = [i for i, t in enumerate(self.tracks) if t.class_name == class_name]
            d_idx = [j for j, d in enumerate(detections) if d.class_name == class_name]
            for i, j in self._match(t_idx, d_idx, detections):
                track, det = self.tracks[i], detections[j]
                track.state = motion.update(track.state, det.position, det.cov)
                track.hits += 1
                track.time_since_update = 0
                matched_tracks.add(i)
                matched_dets.add(j)
        for i, track in enumerate(self.tracks):
            if i not in matched_tracks:
                track.time_since_update += 1
        self.tracks = [t for t in self.tracks if t.time_since_update <= cfg.max_age]
        for j, det in enumerate(detections):
            if j not in matched_dets:
                state = motion.initiate(det.position, det.cov)
                self.tracks.append(Track3D(self.next_id, det.class_name, state, last_frame=frame))
                self.next_id += 1
        early = self.frames_seen <= cfg.min_hits
        return [
            TrackOutput(t.track_id, t.class_name, motion.position(t.state).copy(), motion.velocity(t.state).copy())
            for t in self.tracks
            if t.time_since_update == 0 and (t.hits >= cfg.min_hits or early)
        ]

    def _match(self, t_idx: list[int], d_idx: list[int], detections: list[Detection3D]) -> list[tuple[int, int]]:
        if not t_idx or not d_idx:
            return []
        pred = np.stack([self.motion.position(self.tracks[i].state) for i in t_idx])
        pos = np.stack([detections[j].position for j in d_idx])
        dist = np.linalg.norm(pred[:, None, :] - pos[None, :, :], axis=2)
        gate = self.config.gate_distance + self.config.gate_per_metre * np.array([detections[j].range for j in d_idx])
        cost = np.where(dist <= gate[None, :], dist, _UNMATCHED)
        rows, cols = linear_sum_assignment(cost)
        return [(t_idx[r], d_idx[c]) for r, c in zip(rows, cols) if cost[r, c] < _UNMATCHED]


class TrackLifter:
    """One motion filter per 2D track id: 3D position and velocity of tracks linked in the image."""

    def __init__(self, config: Track3DConfig) -> None:
        self.config = config
        self.motion = build_motion(config)
        self.states: dict[int, tuple[object, int]] = {}

    def update(self, frame: int, track_id: int, position: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        entry = self.states.get(track_id)
        if entry is None:
            state = self.motion.initiate(position, cov)
        else:
            previous, last = entry
            state = self.motion.predict(previous, max(frame - last, 1) / self.config.fps)
            state = self.motion.update(state, position, cov)
        self.states[track_id] = (state, frame)
        return self.motion.position(state).copy(), self.motion.velocity(state).copy()
