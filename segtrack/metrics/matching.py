"""Per-frame mask IoU, the IoU rule switch, and ignore-region filtering (each class of one sequence).

The output of :func:`prepare_sequence` is what every metric reads: for each evaluated class, the
ground-truth and predicted detections with contiguous track ids, and every pair with IoU > 0,
after the unmatched predictions that lie mostly in the ignore region have been dropped. It
reproduces what TrackEval's ``KittiMOTS.get_preprocessed_seq_data`` hands to its metrics, with
every comparison written the same way (so that a pair at exactly 0.5 falls on the same side).

IoU rules (`IOU_RULES`): ``"trackeval"`` matches at ``IoU >= 0.5`` (TrackEval, the official KITTI
MOTS code), ``"mots_tools"`` at ``IoU > 0.5`` (mots_tools, used for the MOTS paper). The rule sets
the 0.5 threshold of CLEAR-MOTS, of IDF1 and of the ignore filter; HOTA integrates over its own
alpha grid (``IoU >= alpha``) under both rules, as HOTA is defined.

Vectorised over the whole sequence, without pycocotools and without a loop over frames: the
validated masks (:class:`segtrack.data.sequence_masks.SequenceMasks`) are sorted foreground pixel
intervals on one axis (frame after frame), disjoint within each side, so every intersection of
a prediction with a ground-truth mask (or the ignore region) is found with two binary searches
per interval. IoU is ``intersection / union`` of integer pixel counts divided in float64, exactly
what pycocotools (and so TrackEval) computes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from segtrack.data import IGNORE, MotsSequence
from segtrack.data.sequence_masks import SequenceMasks

IOU_RULES = ("trackeval", "mots_tools")
# TrackEval writes its thresholds with a float epsilon; the same constant keeps ties identical.
EPS = float(np.finfo("float").eps)


def check_iou_rule(iou_rule: str) -> None:
    if iou_rule not in IOU_RULES:
        raise ValueError(f"iou_rule must be one of {', '.join(IOU_RULES)}, got {iou_rule!r}")


def is_match(similarity: np.ndarray, iou_rule: str) -> np.ndarray:
    """Boolean array: which IoUs count as a match at the 0.5 threshold under ``iou_rule``."""
    if iou_rule == "trackeval":
        return similarity >= 0.5 - EPS
    return similarity > 0.5


def is_match_identity(similarity: np.ndarray, iou_rule: str) -> np.ndarray:
    """The IDF1 threshold test (TrackEval's Identity metric compares with 0.5 without epsilon)."""
    if iou_rule == "trackeval":
        return similarity >= 0.5
    return similarity > 0.5


def _zeros(dtype: type = np.int64) -> np.ndarray:
    return np.zeros(0, dtype=dtype)


@dataclass
class ClassSequence:
    """One class of one sequence, ready for the metrics (TrackEval's preprocessed ``data``).

    Detections, sorted by frame and in file order within a frame: ``gt_frame`` / ``gt_id``
    (``int64 [num_gt_dets]``, ids contiguous ``0..num_gt_ids-1``, ordered like the original ids)
    and ``tracker_frame`` / ``tracker_id`` likewise. The ``pair_*`` arrays (``[M]``) list every
    pair with IoU > 0 over the sequence, sorted by frame, then row, then column: frame,
    contiguous gt id, tracker id, IoU (float64), and the row/column of the pair in the frame's
    ``[G_t, P_t]`` similarity matrix (:meth:`frame_similarity`; rows and columns in file order).
    """

    name: str
    class_name: str
    num_timesteps: int
    gt_frame: np.ndarray = field(default_factory=_zeros)
    gt_id: np.ndarray = field(default_factory=_zeros)
    tracker_frame: np.ndarray = field(default_factory=_zeros)
    tracker_id: np.ndarray = field(default_factory=_zeros)
    num_gt_ids: int = 0
    num_tracker_ids: int = 0
    pair_frame: np.ndarray = field(default_factory=_zeros)
    pair_gt: np.ndarray = field(default_factory=_zeros)
    pair_tracker: np.ndarray = field(default_factory=_zeros)
    pair_sim: np.ndarray = field(default_factory=lambda: _zeros(np.float64))
    pair_row: np.ndarray = field(default_factory=_zeros)
    pair_col: np.ndarray = field(default_factory=_zeros)

    @property
    def num_gt_dets(self) -> int:
        return int(self.gt_frame.size)

    @property
    def num_tracker_dets(self) -> int:
        return int(self.tracker_frame.size)

    @property
    def gt_counts(self) -> np.ndarray:
        """``int64 [T]`` number of ground-truth objects per frame."""
        return np.bincount(self.gt_frame, minlength=self.num_timesteps)[: self.num_timesteps]

    @property
    def tracker_counts(self) -> np.ndarray:
        return np.bincount(self.tracker_frame, minlength=self.num_timesteps)[: self.num_timesteps]

    def all_gt_ids(self) -> np.ndarray:
        return self.gt_id

    def all_tracker_ids(self) -> np.ndarray:
        return self.tracker_id

    def frame_gt_ids(self, t: int) -> np.ndarray:
        """``int64 [G_t]`` contiguous gt ids of frame ``t`` (rows of its similarity matrix)."""
        lo, hi = np.searchsorted(self.gt_frame, (t, t + 1))
        return self.gt_id[lo:hi]

    def frame_tracker_ids(self, t: int) -> np.ndarray:
        """``int64 [P_t]`` contiguous tracker ids of frame ``t`` (columns of its similarity matrix)."""
        lo, hi = np.searchsorted(self.tracker_frame, (t, t + 1))
        return self.tracker_id[lo:hi]

    def frame_similarity(self, t: int) -> np.ndarray:
        """``float64 [G_t, P_t]`` mask IoU of frame ``t`` (zeros where masks do not overlap)."""
        g_lo, g_hi = np.searchsorted(self.gt_frame, (t, t + 1))
        p_lo, p_hi = np.searchsorted(self.tracker_frame, (t, t + 1))
        sim = np.zeros((int(g_hi - g_lo), int(p_hi - p_lo)))
        lo, hi = np.searchsorted(self.pair_frame, (t, t + 1))
        sim[self.pair_row[lo:hi], self.pair_col[lo:hi]] = self.pair_sim[lo:hi]
        return sim


def _relabel(ids: np.ndarray) -> tuple[np.ndarray, int]:
    """Map ids to ``0..K-1`` in increasing order of the original id (as TrackEval does)."""
    if ids.size == 0:
        return _zeros(), 0
    unique, inverse = np.unique(ids, return_inverse=True)
    return inverse.astype(np.int64).reshape(-1), int(unique.size)


def _rank_in_frame(frames: np.ndarray) -> np.ndarray:
    """Position of each element among those of its frame (``frames`` sorted)."""
    return np.arange(frames.size) - np.searchsorted(frames, frames, side="left")


def intersections(gt: SequenceMasks, results: SequenceMasks, tracker_sel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixels shared by each overlapping (ground-truth object, result object) pair of a frame.

    ``tracker_sel`` (``bool [N_results]``) picks the result objects to intersect. Both sides must
    be validated with one image size (disjoint masks within a frame on each side). Returns
    ``(gt_index, result_index, pixels)``, ``int64 [M]`` each, sorted by ``(gt_index,
    result_index)``, only pairs with ``pixels > 0``.
    """
    g_start, g_end, g_owner = gt.sorted_intervals()
    p_start, p_end, p_owner = results.sorted_intervals()
    if g_start.size == 0 or p_start.size == 0:
        return _zeros(), _zeros(), _zeros()
    keep = tracker_sel[p_owner]
    p_start, p_end, p_owner = p_start[keep], p_end[keep], p_owner[keep]
    # Ground-truth intervals are disjoint and sorted, so their ends are sorted too: the ones that
    # meet [s, e) are those ending after s and starting before e.
    first = np.searchsorted(g_end, p_start, side="right")
    count = np.searchsorted(g_start, p_end, side="left") - first
    has = np.flatnonzero(count > 0)
    count = count[has]
    total = int(count.sum())
    if total == 0:
        return _zeros(), _zeros(), _zeros()
    p_idx = np.repeat(has, count)
    # Index of the k-th ground-truth interval met by each prediction interval.
    g_idx = np.repeat(first[has] - (np.cumsum(count) - count), count) + np.arange(total)
    pixels = np.minimum(g_end[g_idx], p_end[p_idx]) - np.maximum(g_start[g_idx], p_start[p_idx])
    key = g_owner[g_idx] * len(results) + p_owner[p_idx]
    # Pieces of one pair mostly come in a row (neighbouring columns): merge those before the sort.
    if key.size > 1:
        new = np.flatnonzero(np.concatenate(([True], key[1:] != key[:-1])))
        key, pixels = key[new], np.add.reduceat(pixels, new)
    unique, inverse = np.unique(key, return_inverse=True)
    summed = np.bincount(inverse.reshape(-1), weights=pixels.astype(np.float64), minlength=unique.size)
    return unique // len(results), unique % len(results), np.rint(summed).astype(np.int64)


def prepare_sequence(
    gt: MotsSequence,
    results: MotsSequence,
    num_timesteps: int,
    classes: dict[str, int],
    iou_rule: str = "trackeval",
    *,
    gt_masks: SequenceMasks | None = None,
    results_masks: SequenceMasks | None = None,
) -> dict[str, ClassSequence]:
    """Match masks and drop predictions in the ignore region, for each class of ``classes``.

    Inputs must already be checked (:func:`segtrack.data.validation.validate_sequence`, whose
    returned masks may be passed as ``gt_masks`` / ``results_masks`` to skip decoding again):
    frames inside ``0..num_timesteps-1``, disjoint masks and unique ids per frame, one image size.

    Ignore filter: a prediction is dropped when it matches no ground-truth mask of its class (IoU
    at the rule's threshold) and more than half of its area lies in the frame's ignore region.
    TrackEval phrases the first condition as "left unmatched by a Hungarian matching on IoU"; the
    two agree because ground-truth masks and the ignore region are disjoint: a prediction with
    IoU >= 0.5 against a ground-truth mask has at least half its pixels inside that mask, so at
    most half in the ignore region, whichever way the Hungarian matching breaks ties.
    """
    check_iou_rule(iou_rule)
    gm = SequenceMasks.from_sequence(gt) if gt_masks is None else gt_masks
    rm = SequenceMasks.from_sequence(results) if results_masks is None else results_masks
    class_ids = np.array(sorted(set(classes.values())), dtype=np.int64)
    tracker_eval = np.isin(rm.class_id, class_ids)

    g_idx, p_idx, inter = intersections(gm, rm, tracker_eval)
    g_area, p_area = gm.areas(), rm.areas()
    g_cls, p_cls = gm.class_id[g_idx], rm.class_id[p_idx]
    same = g_cls == p_cls
    sg, sp, si = g_idx[same], p_idx[same], inter[same]
    iou = si / (g_area[sg] + p_area[sp] - si)
    # Share of each prediction inside the ignore region (intersections of positive area only,
    # so the division never meets an empty mask); pycocotools' iscrowd IoU computes the same.
    ign = g_cls == IGNORE
    in_ignore_pixels = np.bincount(p_idx[ign], weights=inter[ign].astype(np.float64), minlength=len(rm))
    ioa = np.divide(in_ignore_pixels, p_area, out=np.zeros(len(rm)), where=in_ignore_pixels > 0)
    matched = np.zeros(len(rm), dtype=bool)
    matched[sp[is_match(iou, iou_rule)]] = True
    kept = tracker_eval & ~((ioa > 0.5 + EPS) & ~matched)

    prepared: dict[str, ClassSequence] = {}
    for name, cid in classes.items():
        g_sel = np.flatnonzero(gm.class_id == cid)
        p_sel = np.flatnonzero(kept & (rm.class_id == cid))
        gt_id, num_gt_ids = _relabel(gm.obj_id[g_sel])
        tr_id, num_tr_ids = _relabel(rm.obj_id[p_sel])
        data = ClassSequence(
            name=gt.name,
            class_name=name,
            num_timesteps=num_timesteps,
            gt_frame=gm.frame[g_sel],
            gt_id=gt_id,
            tracker_frame=rm.frame[p_sel],
            tracker_id=tr_id,
            num_gt_ids=num_gt_ids,
            num_tracker_ids=num_tr_ids,
        )
        # Object index -> position among this class's detections (-1: not one of them).
        g_pos = np.full(len(gm), -1, dtype=np.int64)
        g_pos[g_sel] = np.arange(g_sel.size)
        p_pos = np.full(len(rm), -1, dtype=np.int64)
        p_pos[p_sel] = np.arange(p_sel.size)
        pair = np.flatnonzero((g_pos[sg] >= 0) & (p_pos[sp] >= 0))
        gi, pi = g_pos[sg[pair]], p_pos[sp[pair]]
        # Pairs come sorted by (gt object, result object), i.e. by frame, row, column.
        data.pair_frame = data.gt_frame[gi]
        data.pair_gt = gt_id[gi]
        data.pair_tracker = tr_id[pi]
        data.pair_sim = iou[pair]
        data.pair_row = _rank_in_frame(data.gt_frame)[gi]
        data.pair_col = _rank_in_frame(data.tracker_frame)[pi]
        prepared[name] = data
    return prepared


def conflict_frames(frame: np.ndarray, row: np.ndarray, col: np.ndarray) -> np.ndarray:
    """Frames (sorted, unique) where some row or column holds more than one of the given pairs.

    Elsewhere the given pairs form a partial one-to-one map, and every maximum-weight assignment
    over positive scores matches exactly those pairs, so no Hungarian solve is needed.
    """
    if frame.size == 0:
        return np.zeros(0, dtype=np.int64)
    big = int(max(row.max(), col.max())) + 1
    bad: list[np.ndarray] = []
    for idx in (row, col):
        key = frame * big + idx
        uniq, counts = np.unique(key, return_counts=True)
        bad.append(uniq[counts > 1] // big)
    return np.unique(np.concatenate(bad))
