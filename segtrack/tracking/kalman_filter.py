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


def _diagonal(std: list[float]) -> np.ndarray:
    """``diag(std ** 2)`` as float64 (the squares are the same IEEE products in NumPy and Python)."""
    out = np.zeros((len(std), len(std)))
    out.flat[:: len(std) + 1] = np.square(std)
    return out


def xyxy_to_xyah(boxes: np.ndarray) -> np.ndarray:
    """``[..., 4]`` boxes ``x1, y1, x2, y2`` to ``cx, cy, w / h, h`` (float64)."""
    boxes = np.asarray(boxes, dtype=np.float64)
    if boxes.shape == (4,):
        # One box (a track's update): Python floats are IEEE doubles, so the same numbers as the
        # array path below, without its dozen small array operations.
        x1, y1, x2, y2 = boxes.tolist()
        w, h = max(x2 - x1, 1.0), max(y2 - y1, 1.0)
        return np.array([x1 + 0.5 * w, y1 + 0.5 * h, w / h, h])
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
        a, h = float(mean[2]), float(mean[3])
        pos, vel = self.std_weight_position * h, self.std_weight_velocity * h
        return _diagonal([pos, pos, 0.5 * self.std_weight_aspect * a, pos, vel, vel, 1e-5, vel])

    def measurement_noise(self, mean: np.ndarray, score: float | None = None) -> np.ndarray:
        """``R [4, 4]``; with NSA and a ``score`` it is scaled by ``1 - score``."""
        a, h = float(mean[2]), float(mean[3])
        pos = self.std_weight_position * h
        r = _diagonal([pos, pos, self.std_weight_aspect * a, pos])
        if self.nsa and score is not None:
            r = (1.0 - float(score)) * r
        return r

    # F and H hold only ones and zeros, so F x, F P F^T, H x, H P H^T and P H^T are written as
    # the slices and sums they amount to: every entry is a sum of at most two nonzero terms,
    # so the numbers are exactly the matrix products' while the small-matrix call overhead,
    # most of the filter's time, goes away.

    def predict(self, mean: np.ndarray, covariance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One step ahead: ``F x``, ``F P F^T + Q`` (Q from the state before the step)."""
        q = self.process_noise(mean)
        new_mean = np.array(mean, dtype=np.float64)
        new_mean[:NDIM] += mean[NDIM:]
        fp = np.array(covariance, dtype=np.float64)
        fp[:NDIM] += covariance[NDIM:]
        fpf = fp.copy()
        fpf[:, :NDIM] += fp[:, NDIM:]
        return new_mean, fpf + q

    def project(self, mean: np.ndarray, covariance: np.ndarray, score: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Distribution of the measurement: ``H x``, ``S = H P H^T + R``."""
        r = self.measurement_noise(mean, score)
        return np.array(mean[:NDIM], dtype=np.float64), covariance[:NDIM, :NDIM] + r

    def update(
        self, mean: np.ndarray, covariance: np.ndarray, measurement: np.ndarray, score: float | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Correct the predicted state with a measurement ``[4]`` (``score`` only matters with NSA)."""
        z = np.asarray(measurement, dtype=np.float64)
        projected_mean, s = self.project(mean, covariance, score)
        # K = P H^T S^-1 as a solve with the symmetric S (never an explicit inverse). NumPy's
        # solve: scipy.linalg's triangular solvers cost milliseconds per 4x4 call here.
        pht = covariance[:, :NDIM]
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

    def update_many(
        self, means: np.ndarray, covariances: np.ndarray, measurements: np.ndarray, scores: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`update` of ``T`` states at once (``[T, 8]``, ``[T, 8, 8]``, ``[T, 4]``, scores
        ``[T]`` for NSA): one batched solve and batched products, which LAPACK and BLAS compute
        matrix by matrix as :meth:`update` does, so the same numbers."""
        means = np.asarray(means, dtype=np.float64).reshape(-1, 2 * NDIM)
        covariances = np.asarray(covariances, dtype=np.float64).reshape(-1, 2 * NDIM, 2 * NDIM)
        z = np.asarray(measurements, dtype=np.float64).reshape(-1, NDIM)
        pos = self.std_weight_position * means[:, 3]
        std = np.stack([pos, pos, self.std_weight_aspect * means[:, 2], pos], axis=1)
        r = np.zeros((means.shape[0], NDIM, NDIM))
        diagonal = np.arange(NDIM)
        r[:, diagonal, diagonal] = np.square(std)
        if self.nsa and scores is not None:
            r = (1.0 - np.asarray(scores, dtype=np.float64).reshape(-1))[:, None, None] * r
        s = covariances[:, :NDIM, :NDIM] + r
        gain = np.linalg.solve(s, covariances[:, :, :NDIM].transpose(0, 2, 1)).transpose(0, 2, 1)
        innovation = z - means[:, :NDIM]
        new_means = means + (gain @ innovation[:, :, None])[:, :, 0]
        new_covariances = covariances - gain @ s @ gain.transpose(0, 2, 1)
        return new_means, new_covariances

    def predict_many(self, means: np.ndarray, covariances: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`predict` of ``T`` states at once (``[T, 8]``, ``[T, 8, 8]``): the same element-wise
        operations on stacked arrays, so the same numbers."""
        means = np.asarray(means, dtype=np.float64).reshape(-1, 2 * NDIM)
        covariances = np.asarray(covariances, dtype=np.float64).reshape(-1, 2 * NDIM, 2 * NDIM)
        a, h = means[:, 2], means[:, 3]
        pos, vel = self.std_weight_position * h, self.std_weight_velocity * h
        std = np.stack([pos, pos, 0.5 * self.std_weight_aspect * a, pos, vel, vel, np.full_like(h, 1e-5), vel], axis=1)
        q = np.zeros_like(covariances)
        diagonal = np.arange(2 * NDIM)
        q[:, diagonal, diagonal] = np.square(std)
        new_means = means.copy()
        new_means[:, :NDIM] += means[:, NDIM:]
        fp = covariances.copy()
        fp[:, :NDIM] += covariances[:, NDIM:]
        fpf = fp.copy()
        fpf[:, :, :NDIM] += fp[:, :, NDIM:]
        return new_means, fpf + q

    def gating_distances(self, means: np.ndarray, covariances: np.ndarray, measurements: np.ndarray) -> np.ndarray:
        """:meth:`gating_distance` (without a score) of ``T`` states at once: ``means [T, 8]``,
        ``covariances [T, 8, 8]``, ``measurements [M, 4]`` -> ``[T, M]``. One batched solve
        instead of ``T``; LAPACK solves each matrix of the batch as it would alone, so the
        numbers are the per-state ones."""
        means = np.asarray(means, dtype=np.float64).reshape(-1, 2 * NDIM)
        covariances = np.asarray(covariances, dtype=np.float64).reshape(-1, 2 * NDIM, 2 * NDIM)
        z = np.asarray(measurements, dtype=np.float64).reshape(-1, NDIM)
        pos = self.std_weight_position * means[:, 3]
        std = np.stack([pos, pos, self.std_weight_aspect * means[:, 2], pos], axis=1)
        s = covariances[:, :NDIM, :NDIM].copy()
        diagonal = np.arange(NDIM)
        s[:, diagonal, diagonal] += np.square(std)
        d = z[None, :, :] - means[:, None, :NDIM]
        return np.einsum("tmj,tjm->tm", d, np.linalg.solve(s, d.transpose(0, 2, 1)))
