"""Motion models of a 3D track: a constant-velocity Kalman filter and a particle filter.

State ``(x, y, z, vx, vy, vz)`` in metres and metres per second (the constant-velocity model of
AB3DMOT, "3D Multi-Object Tracking: A Baseline and New Evaluation Metrics"); white-noise
acceleration of spread ``acceleration_sigma`` drives the velocity. Measurements are 3D positions
with a per-measurement covariance (monocular depth error grows with distance along the viewing
ray). Both models share one interface and hold no track bookkeeping: ``initiate``, ``predict``,
``update`` return a new state, ``position`` and ``velocity`` read it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Spread of a new track's velocity (m/s): unknown at birth, about a car's speed difference.
INITIAL_VELOCITY_SIGMA = 10.0


def _transition(dt: float) -> np.ndarray:
    f = np.eye(6)
    f[:3, 3:] = dt * np.eye(3)
    return f


def _process_noise(dt: float, sigma: float) -> np.ndarray:
    q1 = sigma**2 * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])
    q = np.zeros((6, 6))
    for k in range(3):
        q[np.ix_([k, k + 3], [k, k + 3])] = q1
    return q


@dataclass
class KalmanState:
    mean: np.ndarray  # [6]
    cov: np.ndarray  # [6, 6]


class KalmanMotion:
    """Linear Kalman filter, constant velocity."""

    def __init__(self, acceleration_sigma: float) -> None:
        self.acceleration_sigma = acceleration_sigma

    def initiate(self, position: np.ndarray, cov: np.ndarray) -> KalmanState:
        p = np.zeros((6, 6))
        p[:3, :3] = cov
        p[3:, 3:] = INITIAL_VELOCITY_SIGMA**2 * np.eye(3)
        return KalmanState(np.concatenate([position, np.zeros(3)]), p)

    def predict(self, state: KalmanState, dt: float) -> KalmanState:
        f = _transition(dt)
        return KalmanState(f @ state.mean, f @ state.cov @ f.T + _process_noise(dt, self.acceleration_sigma))

    def update(self, state: KalmanState, position: np.ndarray, cov: np.ndarray) -> KalmanState:
        s = state.cov[:3, :3] + cov
        gain = np.linalg.solve(s, state.cov[:3, :]).T  # [6, 3] = P H^T S^-1 (S symmetric)
        mean = state.mean + gain @ (position - state.mean[:3])
        p = state.cov - gain @ state.cov[:3, :]
        return KalmanState(mean, 0.5 * (p + p.T))

    def position(self, state: KalmanState) -> np.ndarray:
        return state.mean[:3]

    def velocity(self, state: KalmanState) -> np.ndarray:
        return state.mean[3:]

    def position_cov(self, state: KalmanState) -> np.ndarray:
        return state.cov[:3, :3]


@dataclass
class ParticleState:
    particles: np.ndarray  # [N, 6]
    weights: np.ndarray  # [N], sum 1


class ParticleMotion:
    """Regularised particle filter with the same motion and measurement models: systematic
    resampling when the effective sample size drops below half the particles, then a Gaussian
    jitter shaped like the particles' covariance (Silverman's bandwidth) so that resampled copies
    do not collapse onto a few velocities. Seeded: the same inputs give the same tracks."""

    def __init__(self, acceleration_sigma: float, num_particles: int, seed: int) -> None:
        if num_particles < 2:
            raise ValueError(f"num_particles: expected at least 2, got {num_particles}")
        self.acceleration_sigma = acceleration_sigma
        self.num_particles = num_particles
        self.rng = np.random.default_rng(seed)

    def initiate(self, position: np.ndarray, cov: np.ndarray) -> ParticleState:
        n = self.num_particles
        pos = self.rng.multivariate_normal(position, cov, size=n)
        vel = self.rng.normal(0.0, INITIAL_VELOCITY_SIGMA, size=(n, 3))
        return ParticleState(np.concatenate([pos, vel], axis=1), np.full(n, 1.0 / n))

    def predict(self, state: ParticleState, dt: float) -> ParticleState:
        n = state.particles.shape[0]
        accel = self.rng.normal(0.0, self.acceleration_sigma, size=(n, 3))
        p = state.particles.copy()
        p[:, :3] += dt * p[:, 3:] + 0.5 * dt * dt * accel
        p[:, 3:] += dt * accel
        return ParticleState(p, state.weights)

    def update(self, state: ParticleState, position: np.ndarray, cov: np.ndarray) -> ParticleState:
        diff = state.particles[:, :3] - position
        maha = np.einsum("ni,ij,nj->n", diff, np.linalg.inv(cov), diff)
        logw = np.log(np.maximum(state.weights, 1e-300)) - 0.5 * maha
        w = np.exp(logw - logw.max())
        w /= w.sum()
        if 1.0 / np.sum(w * w) < 0.5 * w.size:
            positions = (self.rng.random() + np.arange(w.size)) / w.size
            idx = np.minimum(np.searchsorted(np.cumsum(w), positions), w.size - 1)
            mean = w @ state.particles
            d = state.particles - mean
            cov = (w[:, None] * d).T @ d
            n, dim = w.size, state.particles.shape[1]
            bandwidth = (4.0 / (n * (dim + 2))) ** (1.0 / (dim + 4))
            jitter = self.rng.multivariate_normal(np.zeros(dim), bandwidth**2 * cov + 1e-9 * np.eye(dim), size=n)
            return ParticleState(state.particles[idx] + jitter, np.full(n, 1.0 / n))
        return ParticleState(state.particles, w)

    def position(self, state: ParticleState) -> np.ndarray:
        return state.weights @ state.particles[:, :3]

    def velocity(self, state: ParticleState) -> np.ndarray:
        return state.weights @ state.particles[:, 3:]

    def position_cov(self, state: ParticleState) -> np.ndarray:
        d = state.particles[:, :3] - self.position(state)
        return (state.weights[:, None] * d).T @ d
