"""Stage 4b: joint probabilistic data association (JPDA) weights.

A joint event assigns each target at most one gated measurement and each measurement at most
one target (Bar-Shalom and Fortmann, *Tracking and Data Association*). Its weight is
``prod over assigned pairs (P_D * g_ij / lambda) * prod over missed targets (1 - P_D)``, with
``g_ij`` the measurement's likelihood under the target's prediction (0 outside the gate) and
``lambda`` the clutter density. ``beta_ij`` is the weight of all events that pair ``i`` with ``j``
over the weight of all events. Targets are enumerated per cluster (targets linked through
shared gated measurements); a cluster of more than ``max_cluster`` targets falls back to
independent PDA per target, which keeps the cost bounded in crowds.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import connected_components
from scipy.sparse import csr_matrix


def jpda_weights(
    likelihood: np.ndarray, detection_probability: float, clutter_density: float, max_cluster: int = 8
) -> np.ndarray:
    """``beta [N, M + 1]``: column 0 is "target ``i`` detected by no measurement", column ``1 + j`` measurement ``j``.

    ``likelihood [N, M]`` is ``>= 0`` (0 = outside the gate). Each row sums to 1.
    """
    g = np.asarray(likelihood, dtype=np.float64)
    if g.ndim != 2 or (g < 0).any():
        raise ValueError(f"jpda_weights: likelihood must be a non-negative [N, M] array, got shape {g.shape}")
    n, m = g.shape
    beta = np.zeros((n, m + 1))
    if n == 0:
        return beta
    pd = float(detection_probability)
    ratio = pd * g / float(clutter_density)
    miss = 1.0 - pd
    gated = ratio > 0
    if m == 0:
        beta[:, 0] = 1.0
        return beta
    graph = np.zeros((n + m, n + m), bool)
    graph[:n, n:] = gated
    graph[n:, :n] = gated.T
    _, labels = connected_components(csr_matrix(graph), directed=False)
    for label in np.unique(labels[:n]):
        targets = np.flatnonzero(labels[:n] == label)
        measures = np.flatnonzero(labels[n:] == label)
        sub = ratio[np.ix_(targets, measures)]
        if len(targets) > max_cluster:
            rows = np.concatenate([np.full((len(targets), 1), miss), sub], axis=1)
        else:
            rows = _enumerate(sub, miss)
        rows /= rows.sum(axis=1, keepdims=True)
        beta[targets, 0] = rows[:, 0]
        for col, j in enumerate(measures):
            beta[targets, 1 + j] = rows[:, 1 + col]
    return beta


def _enumerate(ratio: np.ndarray, miss: float) -> np.ndarray:
    """Unnormalised marginals ``[n, m + 1]`` over all feasible joint events of one cluster."""
    n, m = ratio.shape
    out = np.zeros((n, m + 1))
    choice = [0] * n
    used = [False] * m
    options = [[-1] + [int(j) for j in np.flatnonzero(ratio[i] > 0)] for i in range(n)]

    def walk(i: int, weight: float) -> None:
        if i == n:
            for t in range(n):
                out[t, choice[t] + 1] += weight
            return
        for j in options[i]:
            if j < 0:
                choice[i] = -1
                walk(i + 1, weight * miss)
            elif not used[j]:
                used[j] = True
                choice[i] = j
                walk(i + 1, weight * ratio[i, j])
                used[j] = False

    walk(0, 1.0)
    return out
