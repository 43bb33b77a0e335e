"""Distance smoothed along a track: a causal constant-velocity Kalman filter on depth.

State ``(z, dz/dt)``; white-noise acceleration of spread ``acceleration_sigma`` (m/s^2, the
relative acceleration of the object and the ego car); measurement noise proportional to the
depth (``relative_sigma * z``: the monocular cues' error grows with distance), times
``unreliable_scale`` for an estimate whose cue was hidden. Frames a track skips widen the
prediction by the elapsed time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SmoothingConfig:
    relative_sigma: float = 0.04
    acceleration_sigma: float = 2.0
    unreliable_scale: float = 4.0
    fps: float = 10.0


class DepthFilter:
    """The filter of one track; :meth:`update` returns the filtered depth and depth rate (m/s)."""

    def __init__(self, config: SmoothingConfig) -> None:
        self.config = config
        self.state: np.ndarray | None = None
        self.cov = np.zeros((2, 2))
        self.frame = -1

    def update(self, frame: int, z: float, reliable: bool) -> tuple[float, float]:
        cfg = self.config
        if not math.isfinite(z):
            if self.state is None:
                return math.nan, math.nan
            return float(self.state[0]), float(self.state[1])
        r = (cfg.relative_sigma * z * (1.0 if reliable else cfg.unreliable_scale)) ** 2
        if self.state is None:
            self.state = np.array([z, 0.0])
            self.cov = np.diag([r, 10.0**2])
            self.frame = frame
            return z, 0.0
        dt = max(frame - self.frame, 1) / cfg.fps
        f = np.array([[1.0, dt], [0.0, 1.0]])
        g = np.array([0.5 * dt * dt, dt])
        self.state = f @ self.state
        self.cov = f @ self.cov @ f.T + cfg.acceleration_sigma**2 * np.outer(g, g)
        s = self.cov[0, 0] + r
        k = self.cov[:, 0] / s
        self.state = self.state + k * (z - self.state[0])
        self.cov = self.cov - np.outer(k, self.cov[0, :])
        self.frame = frame
        return float(self.state[0]), float(self.state[1])


class TrackSmoother:
    """One :class:`DepthFilter` per track id."""

    def __init__(self, config: SmoothingConfig) -> None:
        self.config = config
        self.filters: dict[int, DepthFilter] = {}

    def update(self, track_id: int, frame: int, z: float, reliable: bool) -> tuple[float, float]:
        filt = self.filters.get(track_id)
        if filt is None:
            filt = self.filters[track_id] = DepthFilter(self.config)
        return filt.update(frame, z, reliable)
