"""Constant-velocity Kalman filter on boxes in (cx, cy, aspect, h) space.

State ``x = (cx, cy, a, h, vcx, vcy, va, vh)`` (``a = w / h``), measurement ``z = (cx, cy, a, h)``.
The filter holds no track state: every method takes ``(mean, covariance)`` and returns new
arrays, so tracks own their state (as in DeepSORT). Noise standard deviations scale with the box
height (``std_weight_position * h``, ``std_weight_velocity * h``) so that the filter behaves the
same for near and far objects. Unlike DeepSORT's fixed aspect deviations (0.01 / 0.1), the aspect
noise is relative (``std_weight_aspect * a``): KITTI cars have aspects near 2-3 that jump when
they are truncated at the image border or occluded, and a fixed 0.1 made the aspect alone exceed
the gate for a third of true frame-to-frame pairs on KITTI MOTS val ground truth.

With ``nsa=True`` (noise-scale-adaptive Kalman, GIAOTracker / seed 003) the measurement noise is
scaled by ``1 - score``: confident detections pull the state harder.
"""

from __future__ import annotations

import numpy as np

NDIM = 4


def xyxy_to_xyah(boxes: np.ndarray) -> np.ndarray:
    """``[..., 4]`` boxes ``x1, y1, x2, y2`` to ``cx, cy, w / h, h`` (float64)."""
    boxes = np.asarray(boxes, dtype=np.float64)
    w = boxes[..., 2] - boxes[..., 0]
    h = boxes[..., 3] - boxes[..., 1]
    # A degenerate box (h = 0, e.g. a one-row mask) would divide by zero; 1 px is its true extent.
    h = np.maximum(h, 1.0)
    w = np.maximum(w, 1.0)
    return np.stack([boxes[..., 0] + 0.5 * w, boxes[..., 1] + 0.5 * h, w / h, h], axis=-1)


def xyah_to_xyxy(xyah: np.ndarray) -> np.ndarray:
    """Inverse of :func:`xyxy_to_xyah`."""
    xyah = np.asarray(xyah, dtype=np.float64)
    h = xyah[..., 3]
    w = xyah[..., 2] * h
    x1 = xyah[..., 0] - 0.5 * w
    y1 = xyah[..., 1] - 0.5 * h
    return np.stack([x1, y1, x1 + w, y1 + h], axis=-1)


class KalmanFilter:
    """Constant velocity, unit time step, in (cx, cy, a, h) measurement space.

    Shapes: ``mean [8]``, ``covariance [8, 8]``, ``measurement [4]``, ``measurements [M, 4]``.
    """

    def __init__(
        self,
        std_weight_position: float = 1.0 / 20.0,
        std_weight_velocity: float = 1.0 / 160.0,
        std_weight_aspect: float = 0.2,
        nsa: bool = False,
    ) -> None:
        self.std_weight_position = float(std_weight_position)
        self.std_weight_velocity = float(std_weight_velocity)
        self.std_weight_aspect = float(std_weight_aspect)
        self.nsa = bool(nsa)
        self.motion = np.eye(2 * NDIM)
        self.motion[:NDIM, NDIM:] = np.eye(NDIM)  # position += velocity (dt = 1 frame)
        self.observation = np.eye(NDIM, 2 * NDIM)

    def initiate(self, measurement: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """New state from one measurement: zero velocity, large velocity uncertainty."""
        z = np.asarray(measurement, dtype=np.float64)
        mean = np.concatenate([z, np.zeros(NDIM)])
        a, h = z[2], z[3]
        std = np.array(
            [
                2 * self.std_weight_position * h,
                2 * self.std_weight_position * h,
                self.std_weight_aspect * a,
                2 * self.std_weight_position * h,
                10 * self.std_weight_velocity * h,
                10 * self.std_weight_velocity * h,
                1e-5,
                10 * self.std_weight_velocity * h,
            ]
        )
        return mean, np.diag(std**2)

    def process_noise(self, mean: np.ndarray) -> np.ndarray:
        """``Q [8, 8]`` for one step from the state ``mean``."""
        a, h = mean[2], mean[3]
        std = np.array(
            [
                self.std_weight_position * h,
                self.std_weight_position * h,
                0.5 * self.std_weight_aspect * a,
                self.std_weight_position * h,
                self.std_weight_velocity * h,
                self.std_weight_velocity * h,
                1e-5,
                self.std_weight_velocity * h,
            ]
        )
        return np.diag(std**2)

    def measurement_noise(self, mean: np.ndarray, score: float | None = None) -> np.ndarray:
        """``R [4, 4]``; with NSA and a ``score`` it is scaled by ``1 - score``."""
        a, h = mean[2], mean[3]
        std = np.array([self.std_weight_position * h, self.std_weight_position * h, self.std_weight_aspect * a, self.std_weight_position * h])
        r = np.diag(std**2)
        if self.nsa and score is not None:
            r = (1.0 - float(score)) * r
        return r

    def predict(self, mean: np.ndarray, covariance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One step ahead: ``F x``, ``F P F^T + Q`` (Q from the state before the step)."""
        q = self.process_noise(mean)
        new_mean = self.motion @ mean
        new_cov = self.motion @ covariance @ self.motion.T + q
        return new_mean, new_cov

    def project(self, mean: np.ndarray, covariance: np.ndarray, score: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Distribution of the measurement: ``H x``, ``S = H P H^T + R``."""
        r = self.measurement_noise(mean, score)
        return self.observation @ mean, self.observation @ covariance @ self.observation.T + r

    def update(
        self, mean: np.ndarray, covariance: np.ndarray, measurement: np.ndarray, score: float | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Correct the predicted state with a measurement ``[4]`` (``score`` only matters with NSA)."""
        z = np.asarray(measurement, dtype=np.float64)
        projected_mean, s = self.project(mean, covariance, score)
        # K = P H^T S^-1 as a solve with the symmetric S (never an explicit inverse). NumPy's
        # solve: scipy.linalg's triangular solvers cost milliseconds per 4x4 call here.
        pht = covariance @ self.observation.T
        gain = np.linalg.solve(s, pht.T).T
        innovation = z - projected_mean
        new_mean = mean + gain @ innovation
        new_cov = covariance - gain @ s @ gain.T
        return new_mean, new_cov

    def gating_distance(self, mean: np.ndarray, covariance: np.ndarray, measurements: np.ndarray, score: float | None = None) -> np.ndarray:
        """Squared Mahalanobis distance ``[M]`` of each measurement ``[M, 4]`` to the projected state.

        Compare with :data:`segtrack.tracking.config.CHI2_95_4DOF` to gate at 95 %.
        """
        z = np.asarray(measurements, dtype=np.float64).reshape(-1, NDIM)
        projected_mean, s = self.project(mean, covariance, score)
        d = z - projected_mean
        return np.einsum("ij,ji->i", d, np.linalg.solve(s, d.T))
