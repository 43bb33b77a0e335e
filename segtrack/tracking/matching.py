"""Pure matching functions: cost matrices, gating, Hungarian assignment, DeepSORT's cascade.

Conventions: rows are tracks, columns are detections. A cost entry that is not finite or above
``max_cost`` is *inadmissible*: that pair is never matched.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from segtrack.tracking.masks import MaskCrop, overlapping_pairs

Matches = list[tuple[int, int]]
AssignmentResult = tuple[Matches, list[int], list[int]]


def embedding_distance(track_embeddings: np.ndarray, detection_embeddings: np.ndarray) -> np.ndarray:
    """Euclidean distances ``float64 [T, N]`` between ``[T, D]`` and ``[N, D]`` vectors."""
    a = np.asarray(track_embeddings, dtype=np.float64)
    b = np.asarray(detection_embeddings, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or (a.shape[0] and b.shape[0] and a.shape[1] != b.shape[1]):
        raise ValueError(f"embedding_distance: expected [T, D] and [N, D] with the same D, got {a.shape} and {b.shape}")
    if a.shape[0] == 0 or b.shape[0] == 0:
        return np.zeros((a.shape[0], b.shape[0]))
    sq = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T
    # Rounding can make the expansion slightly negative for identical vectors.
    return np.sqrt(np.maximum(sq, 0.0))


def mask_boxes(masks: np.ndarray) -> np.ndarray:
    """Tight boxes ``int64 [N, 4]`` (x1, y1, x2, y2 with x2/y2 exclusive) of ``bool [N, H, W]``
    masks; an empty mask gets ``(0, 0, 0, 0)``."""
    masks = np.asarray(masks, dtype=bool)
    out = np.zeros((masks.shape[0], 4), np.int64)
    for i, m in enumerate(masks):
        rows = np.flatnonzero(m.any(axis=1))
        if rows.size == 0:
            continue
        cols = np.flatnonzero(m[rows[0] : rows[-1] + 1].any(axis=0))
        out[i] = (cols[0], rows[0], cols[-1] + 1, rows[-1] + 1)
    return out


def mask_iou(
    track_masks: np.ndarray,
    detection_masks: np.ndarray,
    track_boxes: np.ndarray | None = None,
    detection_boxes: np.ndarray | None = None,
) -> np.ndarray:
    """Mask IoU ``float64 [T, N]`` between boolean masks ``[T, H, W]`` and ``[N, H, W]``.

    ``track_boxes`` / ``detection_boxes`` are the tight boxes of :func:`mask_boxes` (computed when
    left out). Only pairs whose boxes intersect are compared, on the intersection crop, so the
    cost follows the objects' size rather than the image's. Two empty masks have IoU 0.
    """
    a = np.asarray(track_masks, dtype=bool)
    b = np.asarray(detection_masks, dtype=bool)
    if a.ndim != 3 or b.ndim != 3 or a.shape[1:] != b.shape[1:]:
        raise ValueError(f"mask_iou: expected [T, H, W] and [N, H, W] of one image size, got {a.shape} and {b.shape}")
    iou = np.zeros((a.shape[0], b.shape[0]))
    if a.shape[0] == 0 or b.shape[0] == 0:
        return iou
    ba = mask_boxes(a) if track_boxes is None else np.asarray(track_boxes, dtype=np.int64)
    bb = mask_boxes(b) if detection_boxes is None else np.asarray(detection_boxes, dtype=np.int64)
    x1 = np.maximum(ba[:, None, 0], bb[None, :, 0])
    y1 = np.maximum(ba[:, None, 1], bb[None, :, 1])
    x2 = np.minimum(ba[:, None, 2], bb[None, :, 2])
    y2 = np.minimum(ba[:, None, 3], bb[None, :, 3])
    pairs = np.argwhere((x2 > x1) & (y2 > y1))
    if pairs.size == 0:
        return iou
    area_a = {int(i): np.count_nonzero(a[i]) for i in np.unique(pairs[:, 0])}
    area_b = {int(j): np.count_nonzero(b[j]) for j in np.unique(pairs[:, 1])}
    for i, j in pairs:
        ys, xs = slice(y1[i, j], y2[i, j]), slice(x1[i, j], x2[i, j])
        inter = np.count_nonzero(a[i, ys, xs] & b[j, ys, xs])
        union = area_a[int(i)] + area_b[int(j)] - inter
        iou[i, j] = inter / union if union > 0 else 0.0
    return iou


def crop_iou(track_masks: Sequence[MaskCrop], detection_masks: Sequence[MaskCrop]) -> np.ndarray:
    """Mask IoU ``float64 [T, N]`` between :class:`MaskCrop` lists of one frame size: the
    numbers :func:`mask_iou` gives for the frame arrays, computed on the crops (only pairs whose
    tight boxes meet, on the intersection). Two empty masks have IoU 0."""
    iou = np.zeros((len(track_masks), len(detection_masks)))
    if not len(track_masks) or not len(detection_masks):
        return iou
    if track_masks[0].size != detection_masks[0].size:
        raise ValueError(f"crop_iou: masks of frames {track_masks[0].size} and {detection_masks[0].size}; expected one frame size")
    for i, j, x1, y1, x2, y2 in overlapping_pairs(track_masks, detection_masks):
        a, b = track_masks[i], detection_masks[j]
        inter = np.count_nonzero(a.region(x1, y1, x2, y2) & b.region(x1, y1, x2, y2))
        union = a.area + b.area - inter
        iou[i, j] = inter / union if union > 0 else 0.0
    return iou


def combined_cost(
    appearance: np.ndarray,
    max_appearance: float,
    motion: np.ndarray | None = None,
    gating_threshold: float = 9.4877,
    motion_weight: float = 0.0,
    iou: np.ndarray | None = None,
    iou_weight: float = 0.0,
) -> np.ndarray:
    """Normalised, gated cost ``[T, N]`` in ``[0, 1]``; gated pairs are ``inf``.

    - ``appearance``: embedding distances, divided by ``max_appearance`` (so 1 = the threshold).
    - ``motion``: squared Mahalanobis distances, divided by ``gating_threshold``.
    - ``c = motion_weight * motion + (1 - motion_weight) * appearance`` (DeepSORT's lambda).
    - ``iou``: mask IoU; ``c = (1 - iou_weight) * c + iou_weight * (1 - iou)``.

    A pair is gated when its appearance distance exceeds ``max_appearance`` or (with ``motion``)
    its Mahalanobis distance exceeds ``gating_threshold``. Because every admissible term lies in
    ``[0, 1]``, weights are comparable and ``max_cost = 1`` is the natural assignment threshold.
    """
    app = np.asarray(appearance, dtype=np.float64) / max_appearance
    gated = app > 1.0
    cost = app
    if motion is not None:
        mot = np.asarray(motion, dtype=np.float64) / gating_threshold
        if mot.shape != app.shape:
            raise ValueError(f"combined_cost: motion shape {mot.shape} differs from appearance shape {app.shape}")
        gated |= mot > 1.0
        cost = motion_weight * mot + (1.0 - motion_weight) * app
    if iou is not None and iou_weight > 0.0:
        iou = np.asarray(iou, dtype=np.float64)
        if iou.shape != app.shape:
            raise ValueError(f"combined_cost: iou shape {iou.shape} differs from appearance shape {app.shape}")
        cost = (1.0 - iou_weight) * cost + iou_weight * (1.0 - iou)
    return np.where(gated, np.inf, cost)


def linear_assignment(cost: np.ndarray, max_cost: float) -> AssignmentResult:
    """Minimum-cost matching of rows to columns (Hungarian, ``scipy.optimize.linear_sum_assignment``).

    ``cost`` is ``[R, C]`` (R or C may be 0). Entries above ``max_cost`` or not finite are
    inadmissible. Among matchings, the largest number of admissible pairs wins, then the lowest
    total cost (inadmissible entries are replaced by a constant larger than any sum of admissible
    costs before solving). Returns ``(matches [(row, col)], unmatched_rows, unmatched_cols)``,
    each sorted by row / index.
    """
    cost = np.asarray(cost, dtype=np.float64)
    if cost.ndim != 2:
        raise ValueError(f"linear_assignment: cost must be a [rows, cols] matrix, got shape {cost.shape}")
    n_rows, n_cols = cost.shape
    if n_rows == 0 or n_cols == 0:
        return [], list(range(n_rows)), list(range(n_cols))
    admissible = np.isfinite(cost) & (cost <= max_cost)
    if not admissible.any():
        return [], list(range(n_rows)), list(range(n_cols))
    finite = cost[admissible]
    big = float(np.abs(finite).sum() + abs(max_cost) + 1.0) * 2.0
    solved = np.where(admissible, cost, big)
    rows, cols = linear_sum_assignment(solved)
    matches = [(int(r), int(c)) for r, c in zip(rows, cols) if admissible[r, c]]
    matched_rows = {r for r, _ in matches}
    matched_cols = {c for _, c in matches}
    return (
        matches,
        [r for r in range(n_rows) if r not in matched_rows],
        [c for c in range(n_cols) if c not in matched_cols],
    )


CostFunction = Callable[[Sequence[int], Sequence[int]], np.ndarray]


def min_cost_matching(
    cost_fn: CostFunction, max_cost: float, track_indices: Sequence[int], detection_indices: Sequence[int]
) -> AssignmentResult:
    """:func:`linear_assignment` over subsets; ``cost_fn(tracks, dets) -> [len(tracks), len(dets)]``.

    Returned indices are the caller's track / detection indices, not positions in the subsets.
    """
    track_indices = list(track_indices)
    detection_indices = list(detection_indices)
    if not track_indices or not detection_indices:
        return [], track_indices, detection_indices
    cost = np.asarray(cost_fn(track_indices, detection_indices), dtype=np.float64)
    if cost.shape != (len(track_indices), len(detection_indices)):
        raise ValueError(f"cost_fn returned shape {cost.shape}, expected {(len(track_indices), len(detection_indices))}")
    matches, ur, uc = linear_assignment(cost, max_cost)
    return (
        [(track_indices[r], detection_indices[c]) for r, c in matches],
        [track_indices[r] for r in ur],
        [detection_indices[c] for c in uc],
    )


def matching_cascade(
    cost_fn: CostFunction,
    max_cost: float,
    time_since_update: Sequence[int],
    track_indices: Sequence[int] | None = None,
    detection_indices: Sequence[int] | None = None,
) -> AssignmentResult:
    """DeepSORT's matching cascade: tracks seen more recently choose first.

    ``time_since_update[i]`` is track ``i``'s number of frames since its last match (1 = matched in
    the previous frame, counted after prediction). Level ``k = 1, 2, ...`` solves a Hungarian
    problem between the tracks with ``time_since_update == k`` and the detections still free, so
    a track that was just seen is never out-bid by a longer-lost one, even at a higher cost.
    Tracks with ``time_since_update < 1`` join the first level.
    """
    if track_indices is None:
        track_indices = list(range(len(time_since_update)))
    if detection_indices is None:
        raise ValueError("matching_cascade: detection_indices is required (the detections to match)")
    unmatched_detections = list(detection_indices)
    matches: Matches = []
    levels = sorted({max(int(time_since_update[i]), 1) for i in track_indices})
    for level in levels:
        if not unmatched_detections:
            break
        level_tracks = [i for i in track_indices if max(int(time_since_update[i]), 1) == level]
        level_matches, _, unmatched_detections = min_cost_matching(cost_fn, max_cost, level_tracks, unmatched_detections)
        matches += level_matches
    matched = {t for t, _ in matches}
    return sorted(matches), [i for i in track_indices if i not in matched], unmatched_detections
