"""Stage 5: the extended Kalman filter that fuses the cues (Section 2 of "Combining Multiple Tracking
Modalities for Vehicle Tracking in Traffic Intersections").

Each target moves with constant velocity on a plane (the ground plane of the scene when a
homography is given, else the image plane itself): state ``[X, Y, VX, VY]``. The camera sees the
plane through ``homography`` (3x3, image -> plane), so a measured image point is the nonlinear
``h(x) = project(inv(homography) @ [X, Y, 1])``; the filter linearises it at the predicted state
(its Jacobian is exact, see :meth:`PlaneEKF.measure`). With the identity homography it is the
ordinary linear filter.

Cues are fused sequentially: the blob centre and the mean-shift centre are independent
measurements of the same point, each with its own noise ``R``, so :meth:`PlaneEKF.update` runs
once per cue in any order (Bar-Shalom: uncorrelated measurement noise). :meth:`update_pda`
is the JPDA update, with the association weights of :func:`segtrack.classic.jpda.jpda_weights`.

The filter holds no track state: ``(mean, cov)`` in, ``(mean, cov)`` out.
"""

from __future__ import annotations

import numpy as np


class PlaneEKF:
    def __init__(self, homography: np.ndarray | None = None, acceleration_std: float = 1.0) -> None:
        self.to_plane = np.eye(3) if homography is None else np.asarray(homography, dtype=np.float64)
        if self.to_plane.shape != (3, 3):
            raise ValueError(f"PlaneEKF: homography must be 3x3, got shape {self.to_plane.shape}")
        self.to_image = np.linalg.inv(self.to_plane)
        self.F = np.eye(4)
        self.F[0, 2] = self.F[1, 3] = 1.0
        q = float(acceleration_std) ** 2
        # Piecewise-constant white acceleration over one frame.
        g = np.array([[0.5, 0.0], [0.0, 0.5], [1.0, 0.0], [0.0, 1.0]])
        self.Q = q * g @ g.T

    def to_plane_point(self, z: np.ndarray) -> np.ndarray:
        p = self.to_plane @ np.array([z[0], z[1], 1.0])
        return p[:2] / p[2]

    def initiate(self, z: np.ndarray, position_std: float, velocity_std: float) -> tuple[np.ndarray, np.ndarray]:
        """State at an image point ``z [2]``, velocity 0 with std ``velocity_std`` (plane units)."""
        mean = np.zeros(4)
        mean[:2] = self.to_plane_point(np.asarray(z, dtype=np.float64))
        # Position std given in image pixels: carried to the plane by the local Jacobian.
        _, jac = self.measure(mean)
        jp = np.linalg.pinv(jac[:, :2])
        cov = np.zeros((4, 4))
        cov[:2, :2] = (position_std ** 2) * jp @ jp.T
        cov[2:, 2:] = np.eye(2) * velocity_std ** 2
        return mean, cov

    def predict(self, mean: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.F @ mean, self.F @ cov @ self.F.T + self.Q

    def measure(self, mean: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(h(mean) [2], dh/dx [2, 4])``: the image point of the state and its Jacobian."""
        a = self.to_image
        u = a @ np.array([mean[0], mean[1], 1.0])
        z = u[:2] / u[2]
        jac = np.zeros((2, 4))
        # d(u_i / u_2)/dX = (a_i0 - z_i a_20) / u_2, likewise for Y.
        for i in range(2):
            jac[i, 0] = (a[i, 0] - z[i] * a[2, 0]) / u[2]
            jac[i, 1] = (a[i, 1] - z[i] * a[2, 1]) / u[2]
        return z, jac

    def innovation(self, mean: np.ndarray, cov: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(z_pred [2], S [2, 2], H [2, 4])``."""
        z, H = self.measure(mean)
        return z, H @ cov @ H.T + R, H

    def mahalanobis(self, mean: np.ndarray, cov: np.ndarray, points: np.ndarray, R: np.ndarray) -> np.ndarray:
        """Squared Mahalanobis distances ``[M]`` of image ``points [M, 2]`` from the prediction."""
        z, S, _ = self.innovation(mean, cov, R)
        d = np.asarray(points, dtype=np.float64).reshape(-1, 2) - z
        return np.einsum("mi,ij,mj->m", d, np.linalg.inv(S), d)

    def update(self, mean: np.ndarray, cov: np.ndarray, point: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One cue's measurement ``point [2]`` (image) with noise ``R [2, 2]``."""
        z, S, H = self.innovation(mean, cov, R)
        K = cov @ H.T @ np.linalg.inv(S)
        mean = mean + K @ (np.asarray(point, dtype=np.float64) - z)
        # Joseph form: stays symmetric positive definite.
        ikh = np.eye(4) - K @ H
        return mean, ikh @ cov @ ikh.T + K @ R @ K.T

    def update_pda(
        self, mean: np.ndarray, cov: np.ndarray, points: np.ndarray, weights: np.ndarray, miss_weight: float, R: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Probabilistic data association update (Bar-Shalom and Fortmann, *Tracking and Data Association*).

        ``points [M, 2]`` with association weights ``weights [M]``; ``miss_weight`` is the weight
        of "none of them" (all weights sum to 1). The state moves by the weighted innovation; the
        covariance adds the spread of the innovations.
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        weights = np.asarray(weights, dtype=np.float64).reshape(-1)
        if points.shape[0] == 0 or weights.sum() <= 0:
            return mean, cov
        z, S, H = self.innovation(mean, cov, R)
        K = cov @ H.T @ np.linalg.inv(S)
        nu = points - z
        combined = weights @ nu
        mean = mean + K @ combined
        updated = cov - K @ S @ K.T
        spread = (nu * weights[:, None]).T @ nu - np.outer(combined, combined)
        cov = miss_weight * cov + (1.0 - miss_weight) * updated + K @ spread @ K.T
        return mean, 0.5 * (cov + cov.T)
