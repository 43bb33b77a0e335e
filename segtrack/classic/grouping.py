"""Shared pieces of the region splits (:mod:`~segtrack.classic.motion`, :mod:`~segtrack.classic.colour`).

Both cut a region in two when one feature of its pixels (motion vector, chroma) falls into two
groups: :func:`two_means` finds the groups, :func:`separation` says how distinct they are,
:func:`parts_of_groups` turns two pixel groups into two solid parts that cover the region, and
:func:`split_recursively` tries the parts again up to a number of parts.
"""

from __future__ import annotations

from typing import Callable

import cv2
import numpy as np

#: At most this many feature vectors of a region go into its 2-means.
MAX_VECTORS = 2000


def two_means(vectors: np.ndarray, iterations: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """2-means of ``vectors [N, 2]``: ``(labels bool [N], centres [2, 2])`` (label True = centre 1).

    Started from the two extreme vectors along the main axis of their spread, so the result is
    deterministic.
    """
    mean = vectors.mean(axis=0)
    centred = vectors - mean
    cov = centred.T @ centred / max(len(vectors), 1)
    axis = np.linalg.eigh(cov)[1][:, -1]
    along = centred @ axis
    centres = np.stack([vectors[int(np.argmin(along))], vectors[int(np.argmax(along))]]).astype(np.float64)
    labels = np.zeros(len(vectors), bool)
    for _ in range(iterations):
        d0 = ((vectors - centres[0]) ** 2).sum(axis=1)
        d1 = ((vectors - centres[1]) ** 2).sum(axis=1)
        new = d1 < d0
        if new.all() or not new.any():
            break
        centres = np.stack([vectors[~new].mean(axis=0), vectors[new].mean(axis=0)])
        if np.array_equal(new, labels):
            break
        labels = new
    return labels, centres


def sample_two_means(vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """:func:`two_means` on at most :data:`MAX_VECTORS` of ``vectors`` (every k-th), then every vector
    to the nearer centre: ``(labels bool [N], centres [2, 2], separation of the sample)``."""
    sample = vectors[:: max(1, -(-len(vectors) // MAX_VECTORS))]
    sample_labels, centres = two_means(sample)
    labels = ((vectors - centres[1]) ** 2).sum(axis=1) < ((vectors - centres[0]) ** 2).sum(axis=1)
    return labels, centres, separation(sample, sample_labels, centres)


def separation(vectors: np.ndarray, labels: np.ndarray, centres: np.ndarray) -> float:
    """How far apart the two groups' centres are: their distance over the pooled within-group
    std along the line through them (2-means cuts one spread of vectors at about 2.7; two
    distinct groups give more)."""
    gap = centres[1] - centres[0]
    distance = float(np.linalg.norm(gap))
    if distance == 0.0:
        return 0.0
    along = vectors @ (gap / distance)
    pooled = (np.var(along[labels]) * labels.sum() + np.var(along[~labels]) * (~labels).sum()) / len(along)
    return distance / max(float(np.sqrt(pooled)), 1e-6)


def parts_of_groups(crop: np.ndarray, groups: list[np.ndarray], min_area: int) -> list[np.ndarray]:
    """The largest connected piece (``bool`` crop, after a 3x3 opening) of each pixel group inside
    ``crop``, the region's other pixels joining the nearest piece; ``[]`` unless every group has a
    piece of at least ``min_area`` pixels (slivers along a boundary are not parts)."""
    kernel = np.ones((3, 3), np.uint8)
    parts: list[np.ndarray] = []
    for group in groups:
        opened = cv2.morphologyEx((crop & group).astype(np.uint8), cv2.MORPH_OPEN, kernel)
        count, comp, stats, _ = cv2.connectedComponentsWithStats(opened, connectivity=8)
        if count > 1:
            k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
            if stats[k, cv2.CC_STAT_AREA] >= min_area:
                parts.append(comp == k)
    if len(parts) < len(groups) or len(parts) < 2:
        return []
    taken = np.logical_or.reduce(parts)
    rest = crop & ~taken
    if rest.any():
        # Distance of every pixel to each part: a leftover pixel joins the nearest.
        dist = np.stack([cv2.distanceTransform((~p).astype(np.uint8), cv2.DIST_L2, 3) for p in parts])
        nearest = np.argmin(dist, axis=0)
        parts = [p | (rest & (nearest == k)) for k, p in enumerate(parts)]
    return parts


def split_recursively(
    mask: np.ndarray, split_once: Callable[[np.ndarray, tuple[int, int]], list[np.ndarray]], max_parts: int
) -> list[np.ndarray]:
    """``mask`` (``bool [H, W]``) cut by ``split_once(crop, (x0, y0))`` (a crop of the region's box
    and its top-left pixel -> its parts as crops, or ``[]``), each part tried again, at most
    ``max_parts`` disjoint masks covering it; ``[mask]`` when it stays whole."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return [mask]
    y0, y1, x0, x1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    done: list[np.ndarray] = []
    todo = [mask[y0:y1, x0:x1]]
    while todo:
        part = todo.pop(0)
        pieces = split_once(part, (x0, y0)) if len(done) + len(todo) + 2 <= max_parts else []
        if pieces and len(done) + len(todo) + len(pieces) <= max_parts:
            todo = pieces + todo
        else:
            done.append(part)
    if len(done) == 1:
        return [mask]
    out = []
    for piece in done:
        full = np.zeros_like(mask)
        full[y0:y1, x0:x1] = piece
        out.append(full)
    return out
