"""The tracker as a TorchScript module: :class:`segtrack.tracking.Tracker`'s decisions, state in tensors.

``torch.jit.script(ScriptedTracker(config))`` gives a module that a process with torch alone (or
libtorch from C++) runs frame by frame: :meth:`ScriptedTracker.forward` takes one frame's
detections as :class:`~segtrack.tracking.FrameDetections` holds them and returns the frame's
tracked objects in the order :meth:`Tracker.update` returns its ``TrackedObject``; :meth:`reset`
starts a new sequence (ids restart at 1).

What it reproduces, step for step: Kalman prediction; per class (in the config's order) the
score / area filter, one global assignment (or DeepSORT's cascade) on the combined cost
(embedding distance, Mahalanobis motion term and gate, mask IoU term), ByteTrack's second
association on low-scoring detections with its mask IoU gate, EMA or last embedding, n_init
confirmation, keep-alive, then disjoint output masks (score or nearest priority) and the
per-class minimum area. Ids start at 1, are shared by the classes, never reused and skip
10000 (the KITTI MOTS ignore id).

Arithmetic: every cost, threshold and filter step is the NumPy tracker's formula in the same
dtype (float64 costs and Kalman state, float32 scores, boxes and embeddings, exact integer mask
areas and intersections); the assignment is :func:`~segtrack.deploy.assignment.gated_assignment`,
which breaks ties as SciPy does. The dot products and 4x4 solves run in torch's BLAS/LAPACK
instead of NumPy's, so costs and Kalman states can differ from the NumPy tracker's in the last
bits; a decision differs only when a cost lies that close to a threshold or to another cost.

Masks are kept as tight crops with their boxes, so mask work follows the objects' size, not
the frame's; in :meth:`ScriptedTracker.forward` only the input scan and the returned ``[M, H, W]``
masks are full-frame. :meth:`ScriptedTracker.forward_crops` takes and returns crops (same
decisions, same state), for a caller whose detector pastes masks into boxes.

Speed: per-track bookkeeping is tensor operations, each costing microseconds of dispatch in the
TorchScript interpreter, so a frame costs a few hundred of them; the assignment runs on Python
lists (see ``bench/scripted_tracker_speed.py`` for the measured ratios).
"""

from typing import Dict, List, Tuple

import torch
from torch import Tensor, nn

from segtrack.data.mots_objects import IGNORE_ID
from segtrack.deploy.assignment import gated_assignment_lists
from segtrack.tracking.config import TrackerConfig


def _xyxy_to_xyah(boxes: Tensor) -> Tensor:
    """``[M, 4]`` x1y1x2y2 -> ``float64 [M, 4]`` (cx, cy, w / h, h), sides at least 1 px."""
    b = boxes.to(torch.float64)
    w = (b[:, 2] - b[:, 0]).clamp_min(1.0)
    h = (b[:, 3] - b[:, 1]).clamp_min(1.0)
    return torch.stack([b[:, 0] + 0.5 * w, b[:, 1] + 0.5 * h, w / h, h], dim=1)


def _area(mask: Tensor) -> int:
    """Set pixels of a bool tensor, summed in int32 (a bool ``sum`` without a dtype widens
    every element to int64 and is ten times slower)."""
    return int(mask.sum(dtype=torch.int32))


def _first_last(flags: Tensor) -> Tuple[Tensor, Tensor]:
    """First set index and one past the last, per row of ``uint8 [N, L]`` flags (0 and 0 for a
    row without any)."""
    length = int(flags.shape[1])
    first = flags.argmax(1)
    end = length - flags.flip([1]).argmax(1)
    has = flags.amax(1) > 0
    return torch.where(has, first, torch.zeros_like(first)), torch.where(has, end, torch.zeros_like(end))


def _crop_masks(masks: Tensor) -> Tuple[List[Tensor], Tensor, Tensor]:
    """Tight crops (own copies) of ``bool [N, H, W]`` masks, their boxes ``int64 [N, 4]``
    (x1, y1, x2, y2, x2/y2 exclusive; ``(0, 0, 0, 0)`` and a ``[0, 0]`` crop for an empty mask, as
    :class:`~segtrack.tracking.MaskCrop` has them) and their areas ``int64 [N]``.

    The masks are read as bytes (one copy: TorchScript has no bool -> uint8 view) with a max
    over each row (torch's ``any`` and ``amax`` on bool are several times slower); columns are
    then scanned only in each mask's band of set rows."""
    n = int(masks.shape[0])
    if n == 0:
        return [], torch.zeros(0, 4, dtype=torch.int64), torch.zeros(0, dtype=torch.int64)
    data = masks.to(torch.uint8)
    y1, y2 = _first_last(data.amax(2))
    bands: List[List[int]] = torch.stack([y1, y2], dim=1).tolist()
    width = int(masks.shape[2])
    cols: List[Tensor] = []
    for i in range(n):
        top, bottom = bands[i][0], bands[i][1]
        if bottom > top:
            cols.append(data[i, top:bottom].amax(0))
        else:
            cols.append(torch.zeros(width, dtype=torch.uint8))
    x1, x2 = _first_last(torch.stack(cols))
    boxes = torch.stack([x1, y1, x2, y2], dim=1)
    crops: List[Tensor] = []
    areas: List[int] = []
    box_rows: List[List[int]] = boxes.tolist()
    for i in range(n):
        bx1, by1, bx2, by2 = box_rows[i][0], box_rows[i][1], box_rows[i][2], box_rows[i][3]
        crop = masks[i, by1:by2, bx1:bx2].clone()
        crops.append(crop)
        areas.append(_area(crop))
    return crops, boxes, torch.tensor(areas, dtype=torch.int64)


def _tighten_crops(crops: List[Tensor], offsets: Tensor) -> Tuple[List[Tensor], Tensor, Tensor]:
    """:func:`_crop_masks` for masks given as ``bool [h, w]`` crops at frame offsets ``int64
    [N, 2]`` (x, y): tight crops (own copies), their frame boxes and areas, scanning only the
    crops."""
    n = len(crops)
    if n == 0:
        return [], torch.zeros(0, 4, dtype=torch.int64), torch.zeros(0, dtype=torch.int64)
    tight: List[Tensor] = []
    rows_out: List[List[int]] = []
    areas: List[int] = []
    xy: List[List[int]] = offsets.tolist()
    for i in range(n):
        crop = crops[i]
        if crop.numel() == 0:
            tight.append(crop[:0, :0].clone())
            rows_out.append([0, 0, 0, 0])
            areas.append(0)
            continue
        data = crop.to(torch.uint8)
        rows: List[int] = data.amax(1).to(torch.int64).tolist()
        y1 = _first_set(rows)
        if y1 < 0:
            tight.append(crop[:0, :0].clone())
            rows_out.append([0, 0, 0, 0])
            areas.append(0)
            continue
        cols: List[int] = data.amax(0).to(torch.int64).tolist()
        x1 = _first_set(cols)
        y2 = _end_set(rows)
        x2 = _end_set(cols)
        tight.append(crop[y1:y2, x1:x2].clone())
        x, y = xy[i][0], xy[i][1]
        rows_out.append([x + x1, y + y1, x + x2, y + y2])
        areas.append(int(data.sum(dtype=torch.int32)))
    return tight, torch.tensor(rows_out, dtype=torch.int64), torch.tensor(areas, dtype=torch.int64)


def _first_set(flags: List[int]) -> int:
    """Index of the first non-zero flag, -1 if none."""
    for k in range(len(flags)):
        if flags[k] != 0:
            return k
    return -1


def _end_set(flags: List[int]) -> int:
    """One past the last non-zero flag, 0 if none."""
    k = len(flags)
    while k > 0 and flags[k - 1] == 0:
        k -= 1
    return k


def _intersections(crops_a: List[Tensor], boxes_a: Tensor, crops_b: List[Tensor], boxes_b: Tensor) -> Tensor:
    """Shared pixels ``int64 [A, B]`` of two lists of tight crops, counted only where their
    boxes meet, on the boxes' intersection."""
    out = torch.zeros(len(crops_a), len(crops_b), dtype=torch.int64)
    if len(crops_a) == 0 or len(crops_b) == 0:
        return out
    x1 = torch.maximum(boxes_a[:, 0].unsqueeze(1), boxes_b[:, 0].unsqueeze(0))
    y1 = torch.maximum(boxes_a[:, 1].unsqueeze(1), boxes_b[:, 1].unsqueeze(0))
    x2 = torch.minimum(boxes_a[:, 2].unsqueeze(1), boxes_b[:, 2].unsqueeze(0))
    y2 = torch.minimum(boxes_a[:, 3].unsqueeze(1), boxes_b[:, 3].unsqueeze(0))
    pairs = torch.nonzero((x2 > x1) & (y2 > y1))
    if pairs.numel() == 0:
        return out
    i, j = pairs[:, 0], pairs[:, 1]
    rects: List[List[int]] = torch.stack([i, j, x1[i, j], y1[i, j], x2[i, j], y2[i, j], boxes_a[i, 0], boxes_a[i, 1], boxes_b[j, 0], boxes_b[j, 1]], dim=1).tolist()
    counts: List[int] = []
    for r in rects:
        a = crops_a[r[0]][r[3] - r[7] : r[5] - r[7], r[2] - r[6] : r[4] - r[6]]
        b = crops_b[r[1]][r[3] - r[9] : r[5] - r[9], r[2] - r[8] : r[4] - r[8]]
        counts.append(_area(a & b))
    out[i, j] = torch.tensor(counts, dtype=torch.int64)
    return out


def _unused(values: List[int], used: List[int]) -> List[int]:
    """``values`` without the positions in ``used``, in order."""
    free = [True] * len(values)
    for position in used:
        free[position] = False
    out: List[int] = []
    for position in range(len(values)):
        if free[position]:
            out.append(values[position])
    return out


def _disjoint_crops(crops: List[Tensor], boxes: Tensor, ranked: List[int]) -> Tuple[List[Tensor], List[int]]:
    """``output.make_disjoint_crops``: a pixel several masks claim stays with the first of them
    in ``ranked`` (positions into ``crops``, best first); the others lose it. Crops that lose
    nothing are returned as given; also returns the positions of those that lost pixels."""
    n = len(crops)
    out = [c for c in crops]
    changed: List[int] = []
    if n < 2:
        return out, changed
    rank = [0] * n
    for position, index in enumerate(ranked):
        rank[index] = position
    box_rows: List[List[int]] = boxes.tolist()
    for i in range(n):
        ax1, ay1, ax2, ay2 = box_rows[i][0], box_rows[i][1], box_rows[i][2], box_rows[i][3]
        changed_here = False
        mine = crops[i]
        for j in range(n):
            if j == i or rank[j] >= rank[i]:
                continue
            bx1, by1, bx2, by2 = box_rows[j][0], box_rows[j][1], box_rows[j][2], box_rows[j][3]
            x1, y1, x2, y2 = max(ax1, bx1), max(ay1, by1), min(ax2, bx2), min(ay2, by2)
            if x2 <= x1 or y2 <= y1:
                continue
            if not changed_here:
                mine = crops[i].clone()
                changed_here = True
            # A slice assignment, not ``&=`` on a view: TorchScript compiles the latter out of place.
            mine[y1 - ay1 : y2 - ay1, x1 - ax1 : x2 - ax1] = (
                mine[y1 - ay1 : y2 - ay1, x1 - ax1 : x2 - ax1] & ~crops[j][y1 - by1 : y2 - by1, x1 - bx1 : x2 - bx1]
            )
        out[i] = mine
        if changed_here:
            changed.append(i)
    return out, changed


class ScriptedTracker(nn.Module):
    """Online tracker over one sequence, one frame per :meth:`forward` (see the module docstring).

    Built from a :class:`TrackerConfig`; its options are readable attributes of the same names
    (per-class ones as lists parallel to ``class_ids``) and ``config_yaml`` holds the whole
    config in the YAML layout. Options it cannot reproduce raise ``ValueError`` here.
    """

    # Each track's last mask as its tight crop, placed in the frame by mask_boxes. (Declared
    # here, evaluated: TorchScript cannot type an empty list, and this module therefore does
    # not use postponed annotations.)
    crops: List[Tensor]

    def __init__(self, config: TrackerConfig) -> None:
        super().__init__()
        if not isinstance(config, TrackerConfig):
            raise TypeError(f"ScriptedTracker: expected a TrackerConfig, got {type(config).__name__}")
        config.validate()
        self.config_yaml: str = config.to_yaml()
        self.class_ids: List[int] = [int(c) for c in config.classes]
        classes = [config.classes[c] for c in self.class_ids]
        self.score_thresholds: List[float] = [float(c.score_threshold) for c in classes]
        self.low_score_thresholds: List[float] = [float(c.low_score_threshold) for c in classes]
        self.min_mask_areas: List[int] = [int(c.min_mask_area) for c in classes]
        self.max_embedding_distances: List[float] = [float(c.max_embedding_distance) for c in classes]
        self.keep_alives: List[int] = [int(c.keep_alive) for c in classes]
        self.embedding_update: str = config.embedding_update
        self.ema_momentum: float = float(config.ema_momentum)
        self.matching: str = config.matching
        self.n_init: int = int(config.n_init)
        self.kalman: bool = bool(config.kalman)
        self.motion_weight: float = float(config.motion_weight)
        self.nsa: bool = bool(config.nsa)
        self.gating_threshold: float = float(config.gating_threshold)
        self.mask_iou_weight: float = float(config.mask_iou_weight)
        self.std_weight_position: float = float(config.std_weight_position)
        self.std_weight_velocity: float = float(config.std_weight_velocity)
        self.std_weight_aspect: float = float(config.std_weight_aspect)
        self.overlap_priority: str = config.overlap_priority
        self.low_score_min_iou: float = float(config.low_score_min_iou)
        # The KITTI MOTS "ignore region" id, never given to a track.
        self.ignore_id: int = IGNORE_ID
        self.crops = []
        self.reset()

    # -- state -------------------------------------------------------------------------------

    @torch.jit.export
    def reset(self) -> None:
        """Forget all tracks and restart ids at 1 (a new sequence)."""
        self.next_id = 1
        self.frame_count = 0
        self.height = -1
        self.width = -1
        self.embedding_dim = -1
        self.track_ids = torch.zeros(0, dtype=torch.int64)
        self.track_classes = torch.zeros(0, dtype=torch.int64)
        self.track_keep_alive = torch.zeros(0, dtype=torch.int64)
        self.hits = torch.zeros(0, dtype=torch.int64)
        self.ages = torch.zeros(0, dtype=torch.int64)
        self.time_since_update = torch.zeros(0, dtype=torch.int64)
        self.confirmed = torch.zeros(0, dtype=torch.bool)
        self.embeddings = torch.zeros(0, 0, dtype=torch.float32)
        # A new list by slicing: TorchScript makes a literal ``[]`` one shared constant, which
        # the appends of the next sequence would fill.
        self.crops = self.crops[:0]
        self.mask_boxes = torch.zeros(0, 4, dtype=torch.int64)
        self.mask_areas = torch.zeros(0, dtype=torch.int64)
        self.boxes = torch.zeros(0, 4, dtype=torch.float32)
        self.scores = torch.zeros(0, dtype=torch.float32)
        self.means = torch.zeros(0, 8, dtype=torch.float64)
        self.covariances = torch.zeros(0, 8, 8, dtype=torch.float64)

    def num_tracks(self) -> int:
        return int(self.track_ids.shape[0])

    # -- one frame ---------------------------------------------------------------------------

    def forward(self, boxes: Tensor, labels: Tensor, scores: Tensor, masks: Tensor, embeddings: Tensor) -> Dict[str, Tensor]:
        """Track one frame.

        Inputs (N detections, may be 0): ``boxes float32 [N, 4]`` x1y1x2y2 at source resolution,
        ``labels int64 [N]``, ``scores float32 [N]``, ``masks bool [N, H, W]``, ``embeddings
        float32 [N, D]``. Returns ``track_ids int64 [M]``, ``classes int64 [M]``, ``scores
        float32 [M]``, ``boxes float32 [M, 4]``, ``masks bool [M, H, W]`` (disjoint) of the
        confirmed tracks matched in this frame, in track creation order.
        """
        if masks.dim() != 3:
            raise ValueError("ScriptedTracker: masks must be [N, H, W], got {} dimensions".format(masks.dim()))
        boxes, labels, scores, embeddings = self._check_detections(int(masks.shape[0]), boxes, labels, scores, embeddings)
        self._check_size(int(masks.shape[1]), int(masks.shape[2]))
        crops, mask_boxes, areas = _crop_masks(masks.to(device=torch.device("cpu"), dtype=torch.bool))
        out, out_crops = self._step(boxes, labels, scores, crops, mask_boxes, areas, embeddings)
        out_boxes: List[List[int]] = out["mask_boxes"].tolist()
        out_masks = torch.zeros(len(out_crops), self.height, self.width, dtype=torch.bool)
        for i in range(len(out_crops)):
            x1, y1, x2, y2 = out_boxes[i][0], out_boxes[i][1], out_boxes[i][2], out_boxes[i][3]
            out_masks[i, y1:y2, x1:x2] = out_crops[i]
        return {
            "track_ids": out["track_ids"],
            "classes": out["classes"],
            "scores": out["scores"],
            "boxes": out["boxes"],
            "masks": out_masks,
        }

    @torch.jit.export
    def forward_crops(
        self,
        boxes: Tensor,
        labels: Tensor,
        scores: Tensor,
        crops: List[Tensor],
        offsets: Tensor,
        height: int,
        width: int,
        embeddings: Tensor,
    ) -> Tuple[Dict[str, Tensor], List[Tensor]]:
        """Track one frame whose masks come as crops: the decisions of :meth:`forward`, without
        a full-frame pass in or out (a detector pasting masks into its boxes has them so).

        Detection ``i``'s mask is ``crops[i]`` (``bool [h, w]``, need not be tight) with its pixel
        ``[0, 0]`` at frame pixel ``(y, x) = (offsets[i, 1], offsets[i, 0])`` (``offsets int64
        [N, 2]``); the frame is ``height x width``; the other inputs are :meth:`forward`'s.
        Returns the dict of :meth:`forward` with ``mask_boxes int64 [M, 4]`` (x1, y1, x2, y2,
        x2/y2 exclusive) in place of ``masks``, and the masks' tight crops (``bool [y2 - y1,
        x2 - x1]``) in the same order.
        """
        n = len(crops)
        boxes, labels, scores, embeddings = self._check_detections(n, boxes, labels, scores, embeddings)
        self._check_size(height, width)
        if offsets.dim() != 2 or int(offsets.shape[0]) != n or int(offsets.shape[1]) != 2 or offsets.is_floating_point():
            raise ValueError("ScriptedTracker: offsets must be integer [N, 2] (x, y) with N = {} (crops), got {} {}".format(n, offsets.shape, offsets.dtype))
        cpu = torch.device("cpu")
        xy: List[List[int]] = offsets.to(device=cpu, dtype=torch.int64).tolist()
        given: List[Tensor] = []
        for i in range(n):
            crop = crops[i]
            if crop.dim() != 2:
                raise ValueError("ScriptedTracker: crops[{}] must be [h, w], got {} dimensions".format(i, crop.dim()))
            x, y = xy[i][0], xy[i][1]
            if x < 0 or y < 0 or x + int(crop.shape[1]) > width or y + int(crop.shape[0]) > height:
                raise ValueError(
                    "ScriptedTracker: crops[{}] ({} x {} at x = {}, y = {}) does not fit the {} x {} frame".format(
                        i, int(crop.shape[0]), int(crop.shape[1]), x, y, height, width
                    )
                )
            given.append(crop.to(device=cpu, dtype=torch.bool))
        tight, mask_boxes, areas = _tighten_crops(given, offsets.to(device=cpu, dtype=torch.int64).reshape(n, 2))
        return self._step(boxes, labels, scores, tight, mask_boxes, areas, embeddings)

    def _step(
        self, boxes: Tensor, labels: Tensor, scores: Tensor, crops: List[Tensor], mask_boxes: Tensor, areas: Tensor, embeddings: Tensor
    ) -> Tuple[Dict[str, Tensor], List[Tensor]]:
        """One frame on checked inputs whose masks are tight crops: prediction, per-class
        matching and track updates, then the output (see :meth:`_output`)."""
        self._predict()
        deleted = torch.zeros(self.num_tracks(), dtype=torch.bool)
        for k in range(len(self.class_ids)):
            class_id = self.class_ids[k]
            of_class = (labels == class_id) & (areas >= self.min_mask_areas[k])
            dets = torch.nonzero(of_class & (scores >= self.score_thresholds[k])).reshape(-1)
            tracks = torch.nonzero(self.track_classes == class_id).reshape(-1)
            matched_t, matched_d, unmatched_t, unmatched_d = self._match(k, tracks, dets, boxes, crops, mask_boxes, areas, embeddings)
            self._update_tracks(matched_t, matched_d, boxes, scores, crops, mask_boxes, areas, embeddings)
            if self.low_score_thresholds[k] < self.score_thresholds[k]:
                low = torch.nonzero(
                    of_class & (scores >= self.low_score_thresholds[k]) & (scores < self.score_thresholds[k])
                ).reshape(-1)
                unmatched_t = self._continue_with_low_scores(k, unmatched_t, low, boxes, scores, crops, mask_boxes, areas, embeddings)
            if unmatched_t.numel() > 0:
                dies = ~self.confirmed[unmatched_t] | (self.time_since_update[unmatched_t] > self.track_keep_alive[unmatched_t])
                deleted[unmatched_t[dies]] = True
            if unmatched_d.numel() > 0:
                self._start_tracks(k, unmatched_d, boxes, scores, crops, mask_boxes, areas, embeddings)
                deleted = torch.cat([deleted, torch.zeros(unmatched_d.shape[0], dtype=torch.bool)])
        self._keep(~deleted)
        self.frame_count += 1
        return self._output()

    def _check_detections(
        self, n: int, boxes: Tensor, labels: Tensor, scores: Tensor, embeddings: Tensor
    ) -> Tuple[Tensor, Tensor, Tensor, Tensor]:
        """Shapes and values as FrameDetections checks them for ``n`` detections; the embedding
        size must stay that of the sequence's first frame with detections. Returns the inputs in
        the dtypes the tracker computes with, on the CPU."""
        cpu = torch.device("cpu")
        if boxes.dim() != 2 or int(boxes.shape[0]) != n or int(boxes.shape[1]) != 4:
            raise ValueError("ScriptedTracker: boxes must be [N, 4] with N = {} (masks), got {}".format(n, boxes.shape))
        if labels.dim() != 1 or int(labels.shape[0]) != n:
            raise ValueError("ScriptedTracker: labels must be [N] with N = {}, got {}".format(n, labels.shape))
        if scores.dim() != 1 or int(scores.shape[0]) != n:
            raise ValueError("ScriptedTracker: scores must be [N] with N = {}, got {}".format(n, scores.shape))
        if embeddings.dim() != 2 or int(embeddings.shape[0]) != n:
            raise ValueError("ScriptedTracker: embeddings must be [N, D] with N = {}, got {}".format(n, embeddings.shape))
        if labels.is_floating_point():
            raise ValueError("ScriptedTracker: labels must be integer class ids, got {}".format(labels.dtype))
        boxes = boxes.to(device=cpu, dtype=torch.float32)
        labels = labels.to(device=cpu, dtype=torch.int64)
        scores = scores.to(device=cpu, dtype=torch.float32)
        embeddings = embeddings.to(device=cpu, dtype=torch.float32)
        if n > 0:
            valid = torch.isfinite(scores).all() & (scores >= 0.0).all() & (scores <= 1.0).all()
            valid = valid & torch.isfinite(boxes).all() & torch.isfinite(embeddings).all()
            if bool(valid):
                pass
            elif not bool(torch.isfinite(scores).all()) or float(scores.min()) < 0.0 or float(scores.max()) > 1.0:
                raise ValueError("ScriptedTracker: scores must lie in [0, 1], got range [{}, {}]".format(float(scores.min()), float(scores.max())))
            elif not bool(torch.isfinite(boxes).all()):
                raise ValueError("ScriptedTracker: boxes contain NaN or infinite values")
            else:
                raise ValueError("ScriptedTracker: embeddings contain NaN or infinite values")
            dim = int(embeddings.shape[1])
            if self.embedding_dim < 0:
                self.embedding_dim = dim
                self.embeddings = torch.zeros(0, dim, dtype=torch.float32)
            elif dim != self.embedding_dim:
                raise ValueError(
                    "ScriptedTracker: frame {} has {}-d embeddings, earlier frames {}-d".format(self.frame_count, dim, self.embedding_dim)
                )
        return boxes, labels, scores, embeddings

    def _check_size(self, height: int, width: int) -> None:
        """The frame size: positive, and that of the sequence's first frame."""
        if self.height < 0:
            if height <= 0 or width <= 0:
                raise ValueError("ScriptedTracker: masks must have a positive frame size, got {} x {}".format(height, width))
            self.height = height
            self.width = width
        elif height != self.height or width != self.width:
            raise ValueError(
                "ScriptedTracker: frame {} has size ({}, {}), the sequence so far ({}, {}); call reset() between sequences".format(
                    self.frame_count, height, width, self.height, self.width
                )
            )

    # -- Kalman filter (segtrack.tracking.kalman_filter, the same element-wise formulas) -----

    def _predict(self) -> None:
        self.ages = self.ages + 1
        self.time_since_update = self.time_since_update + 1
        if not self.kalman or self.num_tracks() == 0:
            return
        means, covariances = self.means, self.covariances
        a, h = means[:, 2], means[:, 3]
        pos = self.std_weight_position * h
        vel = self.std_weight_velocity * h
        std = torch.stack([pos, pos, (0.5 * self.std_weight_aspect) * a, pos, vel, vel, torch.full_like(h, 1e-5), vel], dim=1)
        q = torch.diag_embed(std * std)
        new_means = means.clone()
        new_means[:, :4] = means[:, :4] + means[:, 4:]
        fp = covariances.clone()
        fp[:, :4] = covariances[:, :4] + covariances[:, 4:]
        fpf = fp.clone()
        fpf[:, :, :4] = fp[:, :, :4] + fp[:, :, 4:]
        self.means = new_means
        self.covariances = fpf + q

    def _measurement_std(self, means: Tensor) -> Tensor:
        pos = self.std_weight_position * means[:, 3]
        return torch.stack([pos, pos, self.std_weight_aspect * means[:, 2], pos], dim=1)

    def _gating_distances(self, tracks: Tensor, boxes: Tensor) -> Tensor:
        """Squared Mahalanobis distances ``[T, M]`` of the boxes to the tracks' projected states."""
        means = self.means[tracks]
        covariances = self.covariances[tracks]
        z = _xyxy_to_xyah(boxes)
        std = self._measurement_std(means)
        s = covariances[:, :4, :4] + torch.diag_embed(std * std)
        d = z.unsqueeze(0) - means[:, :4].unsqueeze(1)
        solved = torch.linalg.solve(s, d.transpose(1, 2))
        return (d * solved.transpose(1, 2)).sum(2)

    def _kalman_update(self, tracks: Tensor, boxes: Tensor, scores: Tensor) -> None:
        means = self.means[tracks]
        covariances = self.covariances[tracks]
        z = _xyxy_to_xyah(boxes)
        std = self._measurement_std(means)
        r = torch.diag_embed(std * std)
        if self.nsa:
            r = (1.0 - scores.to(torch.float64)).reshape(-1, 1, 1) * r
        s = covariances[:, :4, :4] + r
        gain = torch.linalg.solve(s, covariances[:, :, :4].transpose(1, 2)).transpose(1, 2)
        innovation = z - means[:, :4]
        self.means[tracks] = means + torch.matmul(gain, innovation.unsqueeze(2))[:, :, 0]
        self.covariances[tracks] = covariances - torch.matmul(torch.matmul(gain, s), gain.transpose(1, 2))

    def _kalman_initiate(self, boxes: Tensor) -> Tuple[Tensor, Tensor]:
        z = _xyxy_to_xyah(boxes)
        a, h = z[:, 2], z[:, 3]
        pos = (2 * self.std_weight_position) * h
        vel = (10 * self.std_weight_velocity) * h
        std = torch.stack([pos, pos, self.std_weight_aspect * a, pos, vel, vel, torch.full_like(h, 1e-5), vel], dim=1)
        return torch.cat([z, torch.zeros_like(z)], dim=1), torch.diag_embed(std * std)

    # -- matching ----------------------------------------------------------------------------

    def _mask_iou(self, tracks: Tensor, dets: Tensor, crops: List[Tensor], mask_boxes: Tensor, areas: Tensor) -> Tensor:
        """Mask IoU ``float64 [T, N]`` of the tracks' last masks and the detections
        (``matching.crop_iou``): pixels counted on the intersection of the tight boxes, one
        correctly rounded division, 0 where the boxes do not meet or the union is empty."""
        track_list: List[int] = tracks.tolist()
        det_list: List[int] = dets.tolist()
        inter = _intersections(
            [self.crops[i] for i in track_list], self.mask_boxes[tracks], [crops[j] for j in det_list], mask_boxes[dets]
        )
        union = self.mask_areas[tracks].unsqueeze(1) + areas[dets].unsqueeze(0) - inter
        iou = inter.to(torch.float64) / union.clamp_min(1).to(torch.float64)
        return torch.where(union > 0, iou, torch.zeros_like(iou))

    def _cost(self, k: int, tracks: Tensor, dets: Tensor, boxes: Tensor, crops: List[Tensor], mask_boxes: Tensor, areas: Tensor, embeddings: Tensor) -> Tensor:
        """``matching.combined_cost`` of tracks x detections: ``float64 [T, N]``, gated pairs inf."""
        a = self.embeddings[tracks].to(torch.float64)
        b = embeddings[dets].to(torch.float64)
        sq = (a * a).sum(1).unsqueeze(1) + (b * b).sum(1).unsqueeze(0) - torch.matmul(2.0 * a, b.t())
        app = sq.clamp_min(0.0).sqrt() / self.max_embedding_distances[k]
        gated = app > 1.0
        cost = app
        if self.kalman:
            mot = self._gating_distances(tracks, boxes[dets]) / self.gating_threshold
            gated = gated | (mot > 1.0)
            cost = self.motion_weight * mot + (1.0 - self.motion_weight) * app
        if self.mask_iou_weight > 0.0:
            iou = self._mask_iou(tracks, dets, crops, mask_boxes, areas)
            cost = (1.0 - self.mask_iou_weight) * cost + self.mask_iou_weight * (1.0 - iou)
        return torch.where(gated, torch.full_like(cost, float("inf")), cost)

    def _min_cost_matching(
        self, k: int, tracks: Tensor, dets: Tensor, boxes: Tensor, crops: List[Tensor], mask_boxes: Tensor, areas: Tensor, embeddings: Tensor
    ) -> Tuple[Tensor, Tensor, Tensor, Tensor]:
        """``matching.min_cost_matching``: (matched tracks, their detections, unmatched tracks,
        unmatched detections), all as the caller's indices, matches by ascending track."""
        if tracks.numel() == 0 or dets.numel() == 0:
            return tracks[:0], dets[:0], tracks, dets
        cost = self._cost(k, tracks, dets, boxes, crops, mask_boxes, areas, embeddings)
        flat: List[float] = cost.to(torch.float64).reshape(-1).tolist()
        rows, cols = gated_assignment_lists(flat, int(tracks.shape[0]), int(dets.shape[0]), 1.0)
        track_list: List[int] = tracks.tolist()
        det_list: List[int] = dets.tolist()
        return (
            torch.tensor([track_list[r] for r in rows], dtype=torch.int64),
            torch.tensor([det_list[c] for c in cols], dtype=torch.int64),
            torch.tensor(_unused(track_list, rows), dtype=torch.int64),
            torch.tensor(_unused(det_list, cols), dtype=torch.int64),
        )

    def _match(
        self, k: int, tracks: Tensor, dets: Tensor, boxes: Tensor, crops: List[Tensor], mask_boxes: Tensor, areas: Tensor, embeddings: Tensor
    ) -> Tuple[Tensor, Tensor, Tensor, Tensor]:
        if self.matching != "cascade":
            return self._min_cost_matching(k, tracks, dets, boxes, crops, mask_boxes, areas, embeddings)
        # DeepSORT's cascade: tracks seen more recently choose first (matching.matching_cascade).
        levels = self.time_since_update[tracks].clamp_min(1)
        matched_t: List[Tensor] = []
        matched_d: List[Tensor] = []
        free = dets
        level_values: List[int] = torch.unique(levels).tolist()
        for level in level_values:
            if free.numel() == 0:
                break
            mt, md, _, free = self._min_cost_matching(k, tracks[levels == level], free, boxes, crops, mask_boxes, areas, embeddings)
            matched_t.append(mt)
            matched_d.append(md)
        if len(matched_t) == 0:
            return tracks[:0], dets[:0], tracks, free
        all_t = torch.cat(matched_t)
        all_d = torch.cat(matched_d)
        order = torch.argsort(all_t)
        is_matched = torch.zeros(self.num_tracks(), dtype=torch.bool)
        is_matched[all_t] = True
        return all_t[order], all_d[order], tracks[~is_matched[tracks]], free

    def _continue_with_low_scores(
        self, k: int, unmatched: Tensor, low: Tensor, boxes: Tensor, scores: Tensor, crops: List[Tensor], mask_boxes: Tensor, areas: Tensor, embeddings: Tensor
    ) -> Tensor:
        """ByteTrack's second association (``Tracker._continue_with_low_scores``): detections
        ``low`` continue unmatched tracks seen in the previous frame whose last mask they overlap
        by at least ``low_score_min_iou``; returns the tracks still unmatched."""
        candidates = unmatched[self.time_since_update[unmatched] == 1]
        if candidates.numel() == 0 or low.numel() == 0:
            return unmatched
        cost = self._cost(k, candidates, low, boxes, crops, mask_boxes, areas, embeddings)
        iou = self._mask_iou(candidates, low, crops, mask_boxes, areas)
        cost = torch.where(iou < self.low_score_min_iou, torch.full_like(cost, float("inf")), cost)
        flat: List[float] = cost.to(torch.float64).reshape(-1).tolist()
        rows_list, cols_list = gated_assignment_lists(flat, int(candidates.shape[0]), int(low.shape[0]), 1.0)
        rows = torch.tensor(rows_list, dtype=torch.int64)
        cols = torch.tensor(cols_list, dtype=torch.int64)
        self._update_tracks(candidates[rows], low[cols], boxes, scores, crops, mask_boxes, areas, embeddings)
        is_matched = torch.zeros(self.num_tracks(), dtype=torch.bool)
        is_matched[candidates[rows]] = True
        return unmatched[~is_matched[unmatched]]

    # -- track life cycle --------------------------------------------------------------------

    def _update_tracks(
        self, tracks: Tensor, dets: Tensor, boxes: Tensor, scores: Tensor, crops: List[Tensor], mask_boxes: Tensor, areas: Tensor, embeddings: Tensor
    ) -> None:
        """Matched tracks take over their detections (``Track.update``), Kalman corrected."""
        if tracks.numel() == 0:
            return
        if self.embedding_update == "ema":
            m = self.ema_momentum
            self.embeddings[tracks] = m * self.embeddings[tracks] + (1.0 - m) * embeddings[dets]
        else:
            self.embeddings[tracks] = embeddings[dets]
        track_list: List[int] = tracks.tolist()
        det_list: List[int] = dets.tolist()
        for t, d in zip(track_list, det_list):
            self.crops[t] = crops[d]
        self.mask_boxes[tracks] = mask_boxes[dets]
        self.mask_areas[tracks] = areas[dets]
        self.boxes[tracks] = boxes[dets]
        self.scores[tracks] = scores[dets]
        hits = self.hits[tracks] + 1
        self.hits[tracks] = hits
        self.time_since_update[tracks] = 0
        self.confirmed[tracks] = self.confirmed[tracks] | (hits >= self.n_init)
        if self.kalman:
            self._kalman_update(tracks, boxes[dets], scores[dets])

    def _start_tracks(self, k: int, dets: Tensor, boxes: Tensor, scores: Tensor, crops: List[Tensor], mask_boxes: Tensor, areas: Tensor, embeddings: Tensor) -> None:
        """One new track per detection of ``dets``, in that order (ids skip IGNORE_ID)."""
        ids: List[int] = []
        for _ in range(int(dets.shape[0])):
            if self.next_id == self.ignore_id:
                self.next_id += 1
            ids.append(self.next_id)
            self.next_id += 1
        count = len(ids)
        ones = torch.ones(count, dtype=torch.int64)
        self.track_ids = torch.cat([self.track_ids, torch.tensor(ids, dtype=torch.int64)])
        self.track_classes = torch.cat([self.track_classes, ones * self.class_ids[k]])
        self.track_keep_alive = torch.cat([self.track_keep_alive, ones * self.keep_alives[k]])
        self.hits = torch.cat([self.hits, ones])
        self.ages = torch.cat([self.ages, ones])
        self.time_since_update = torch.cat([self.time_since_update, ones * 0])
        self.confirmed = torch.cat([self.confirmed, torch.full([count], self.n_init <= 1, dtype=torch.bool)])
        self.embeddings = torch.cat([self.embeddings, embeddings[dets]])
        det_list: List[int] = dets.tolist()
        for d in det_list:
            self.crops.append(crops[d])
        self.mask_boxes = torch.cat([self.mask_boxes, mask_boxes[dets]])
        self.mask_areas = torch.cat([self.mask_areas, areas[dets]])
        self.boxes = torch.cat([self.boxes, boxes[dets]])
        self.scores = torch.cat([self.scores, scores[dets]])
        if self.kalman:
            means, covariances = self._kalman_initiate(boxes[dets])
        else:
            means = torch.zeros(count, 8, dtype=torch.float64)
            covariances = torch.zeros(count, 8, 8, dtype=torch.float64)
        self.means = torch.cat([self.means, means])
        self.covariances = torch.cat([self.covariances, covariances])

    def _keep(self, keep: Tensor) -> None:
        """Drop the tracks where ``keep`` is False (order of the others unchanged)."""
        if bool(keep.all()):
            return
        self.track_ids = self.track_ids[keep]
        self.track_classes = self.track_classes[keep]
        self.track_keep_alive = self.track_keep_alive[keep]
        self.hits = self.hits[keep]
        self.ages = self.ages[keep]
        self.time_since_update = self.time_since_update[keep]
        self.confirmed = self.confirmed[keep]
        self.embeddings = self.embeddings[keep]
        kept: List[int] = torch.nonzero(keep).reshape(-1).tolist()
        self.crops = [self.crops[i] for i in kept]
        self.mask_boxes = self.mask_boxes[keep]
        self.mask_areas = self.mask_areas[keep]
        self.boxes = self.boxes[keep]
        self.scores = self.scores[keep]
        self.means = self.means[keep]
        self.covariances = self.covariances[keep]

    # -- output ------------------------------------------------------------------------------

    def _output(self) -> Tuple[Dict[str, Tensor], List[Tensor]]:
        """Confirmed tracks matched this frame, masks made disjoint (a pixel goes to the first
        claimant in the stable order of decreasing score, or of decreasing box bottom with
        ``overlap_priority: nearest``), then the per-class minimum area. Returns ``track_ids``,
        ``classes``, ``scores``, ``boxes`` and ``mask_boxes`` (the tracks' tight mask boxes; a
        crop that lost pixels keeps its box) and the masks' crops."""
        live = torch.nonzero(self.confirmed & (self.time_since_update == 0)).reshape(-1)
        if self.overlap_priority == "nearest":
            priority = self.boxes[live, 3].to(torch.float64)
        else:
            priority = self.scores[live].to(torch.float64)
        order = torch.argsort(-priority, stable=True)
        live_list: List[int] = live.tolist()
        ranked: List[int] = order.tolist()
        boxes = self.mask_boxes[live]
        disjoint, changed = _disjoint_crops([self.crops[i] for i in live_list], boxes, ranked)
        areas = self.mask_areas[live]
        if len(changed) > 0:
            areas = areas.clone()
            areas[torch.tensor(changed, dtype=torch.int64)] = torch.tensor([_area(disjoint[i]) for i in changed], dtype=torch.int64)
        classes = self.track_classes[live]
        min_area = torch.zeros_like(classes)
        for k in range(len(self.class_ids)):
            min_area = torch.where(classes == self.class_ids[k], torch.full_like(classes, self.min_mask_areas[k]), min_area)
        keep = (areas > 0) & (areas >= min_area)
        kept: List[int] = torch.nonzero(keep).reshape(-1).tolist()
        selected = live[keep]
        return {
            "track_ids": self.track_ids[selected],
            "classes": classes[keep],
            "scores": self.scores[selected],
            "boxes": self.boxes[selected],
            "mask_boxes": boxes[keep],
        }, [disjoint[i] for i in kept]
