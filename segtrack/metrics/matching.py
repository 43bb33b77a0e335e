"""Per-frame mask IoU, the IoU rule switch, and ignore-region filtering (one class of one sequence).

The output of :func:`prepare_sequence` is what every metric reads: for each evaluated class, per
frame, the contiguous ground-truth and predicted track ids and their mask-IoU matrix, after the
unmatched predictions that lie mostly in the ignore region have been dropped. It reproduces what
TrackEval's ``KittiMOTS.get_preprocessed_seq_data`` hands to its metrics, with every comparison
written the same way (so that a pair at exactly 0.5 falls on the same side).

IoU rules (`IOU_RULES`): ``"trackeval"`` matches at ``IoU >= 0.5`` (TrackEval, the official KITTI
MOTS code), ``"mots_tools"`` at ``IoU > 0.5`` (mots_tools, used for the MOTS paper). The rule sets
the 0.5 threshold of CLEAR-MOTS, of IDF1 and of the ignore filter; HOTA integrates over its own
alpha grid (``IoU >= alpha``) under both rules, as HOTA is defined.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pycocotools import mask as mask_utils

from segtrack.data import IGNORE, MotsObject, MotsSequence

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


def _rle(obj: MotsObject) -> dict:
    return {"size": [obj.height, obj.width], "counts": obj.rle.encode("ascii")}


@dataclass
class ClassSequence:
    """One class of one sequence, ready for the metrics (TrackEval's preprocessed ``data``).

    Per frame ``t`` (``0 <= t < num_timesteps``): ``gt_ids[t]`` int64 ``[G_t]`` and
    ``tracker_ids[t]`` int64 ``[P_t]`` are contiguous ids (``0..num_gt_ids-1``,
    ``0..num_tracker_ids-1``, ordered like the original ids), in file order; ``similarity[t]`` is
    float64 ``[G_t, P_t]`` mask IoU. The ``pair_*`` arrays list every pair with IoU > 0 over the
    whole sequence, sorted by frame (then row, column): frame, contiguous gt id, tracker id, IoU,
    and the row/column inside the frame's matrix.
    """

    name: str
    class_name: str
    num_timesteps: int
    gt_ids: list[np.ndarray]
    tracker_ids: list[np.ndarray]
    similarity: list[np.ndarray]
    num_gt_ids: int = 0
    num_tracker_ids: int = 0
    num_gt_dets: int = 0
    num_tracker_dets: int = 0
    pair_frame: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    pair_gt: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    pair_tracker: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    pair_sim: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.float64))
    pair_row: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    pair_col: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def gt_counts(self) -> np.ndarray:
        """``int64 [T]`` number of ground-truth objects per frame."""
        return np.fromiter((len(x) for x in self.gt_ids), dtype=np.int64, count=self.num_timesteps)

    @property
    def tracker_counts(self) -> np.ndarray:
        return np.fromiter((len(x) for x in self.tracker_ids), dtype=np.int64, count=self.num_timesteps)

    def all_gt_ids(self) -> np.ndarray:
        return np.concatenate(self.gt_ids) if self.gt_ids else np.zeros(0, dtype=np.int64)

    def all_tracker_ids(self) -> np.ndarray:
        return np.concatenate(self.tracker_ids) if self.tracker_ids else np.zeros(0, dtype=np.int64)


def _relabel(ids_per_frame: list[np.ndarray]) -> tuple[list[np.ndarray], int]:
    """Map ids to ``0..K-1`` in increasing order of the original id (as TrackEval does)."""
    sizes = [len(x) for x in ids_per_frame]
    flat = np.concatenate(ids_per_frame) if ids_per_frame else np.zeros(0, dtype=np.int64)
    if flat.size == 0:
        return [np.zeros(0, dtype=np.int64) for _ in ids_per_frame], 0
    unique, inverse = np.unique(flat, return_inverse=True)
    return np.split(inverse.astype(np.int64), np.cumsum(sizes)[:-1]), int(unique.size)


def prepare_sequence(
    gt: MotsSequence,
    results: MotsSequence,
    num_timesteps: int,
    classes: dict[str, int],
    iou_rule: str = "trackeval",
) -> dict[str, ClassSequence]:
    """Match masks frame by frame and drop predictions in the ignore region, for each class.

    Inputs must already be checked (:mod:`segtrack.metrics.checks`): frames inside
    ``0..num_timesteps-1``, disjoint masks and unique ids per frame, one image size.

    Ignore filter: a prediction is dropped when it matches no ground-truth mask of its class (IoU
    at the rule's threshold) and more than half of its area lies in the frame's ignore region.
    TrackEval phrases the first condition as "left unmatched by a Hungarian matching on IoU"; the
    two agree because ground-truth masks and the ignore region are disjoint: a prediction with
    IoU >= 0.5 against a ground-truth mask has at least half its pixels inside that mask, so at
    most half in the ignore region, whichever way the Hungarian matching breaks ties.
    """
    check_iou_rule(iou_rule)
    class_ids = {cid: name for name, cid in classes.items()}
    out_gt_ids: dict[str, list[np.ndarray]] = {n: [] for n in classes}
    out_tr_ids: dict[str, list[np.ndarray]] = {n: [] for n in classes}
    out_sim: dict[str, list[np.ndarray]] = {n: [] for n in classes}
    empty_ids = np.zeros(0, dtype=np.int64)

    for t in range(num_timesteps):
        gt_objs = [o for o in gt.frames.get(t, ()) if o.class_id in class_ids]
        ignore_objs = [o for o in gt.frames.get(t, ()) if o.class_id == IGNORE]
        tr_objs = [o for o in results.frames.get(t, ()) if o.class_id in class_ids]
        gt_cls = np.fromiter((o.class_id for o in gt_objs), dtype=np.int64, count=len(gt_objs))
        tr_cls = np.fromiter((o.class_id for o in tr_objs), dtype=np.int64, count=len(tr_objs))
        gt_id = np.fromiter((o.obj_id for o in gt_objs), dtype=np.int64, count=len(gt_objs))
        tr_id = np.fromiter((o.obj_id for o in tr_objs), dtype=np.int64, count=len(tr_objs))
        tr_rles = [_rle(o) for o in tr_objs]
        if gt_objs and tr_objs:
            # One pycocotools call for all classes; the bounding-box pre-test makes the
            # cross-class pairs nearly free.
            iou = np.asarray(mask_utils.iou([_rle(o) for o in gt_objs], tr_rles, [0] * len(tr_objs)))
            iou = iou.reshape(len(gt_objs), len(tr_objs))
        else:
            iou = np.zeros((len(gt_objs), len(tr_objs)))
        if ignore_objs and tr_objs:
            ignore_rle = (
                _rle(ignore_objs[0])
                if len(ignore_objs) == 1
                else mask_utils.merge([_rle(o) for o in ignore_objs], intersect=False)
            )
            # iscrowd=1 makes pycocotools divide the intersection by the prediction's area (IoA).
            ioa = np.asarray(mask_utils.iou(tr_rles, [ignore_rle], [1])).reshape(len(tr_objs))
            in_ignore = ioa > 0.5 + EPS
        else:
            in_ignore = np.zeros(len(tr_objs), dtype=bool)

        for cid, name in class_ids.items():
            g_sel = gt_cls == cid
            p_sel = tr_cls == cid
            sim = iou[g_sel][:, p_sel]
            matched = is_match(sim, iou_rule).any(axis=0)
            keep = ~(in_ignore[p_sel] & ~matched)
            if not keep.all():
                sim = sim[:, keep]
            out_gt_ids[name].append(gt_id[g_sel] if g_sel.any() else empty_ids)
            out_tr_ids[name].append(tr_id[p_sel][keep] if p_sel.any() else empty_ids)
            out_sim[name].append(sim)

    prepared: dict[str, ClassSequence] = {}
    for name in classes:
        gt_ids, num_gt_ids = _relabel(out_gt_ids[name])
        tr_ids, num_tr_ids = _relabel(out_tr_ids[name])
        data = ClassSequence(
            name=gt.name,
            class_name=name,
            num_timesteps=num_timesteps,
            gt_ids=gt_ids,
            tracker_ids=tr_ids,
            similarity=out_sim[name],
            num_gt_ids=num_gt_ids,
            num_tracker_ids=num_tr_ids,
            num_gt_dets=sum(len(x) for x in gt_ids),
            num_tracker_dets=sum(len(x) for x in tr_ids),
        )
        _fill_pairs(data)
        prepared[name] = data
    return prepared


def _fill_pairs(data: ClassSequence) -> None:
    frames, gts, trs, sims, rows, cols = [], [], [], [], [], []
    for t, sim in enumerate(data.similarity):
        if sim.size == 0:
            continue
        r, c = np.nonzero(sim > 0)
        if r.size == 0:
            continue
        frames.append(np.full(r.size, t, dtype=np.int64))
        gts.append(data.gt_ids[t][r])
        trs.append(data.tracker_ids[t][c])
        sims.append(sim[r, c])
        rows.append(r)
        cols.append(c)
    if frames:
        data.pair_frame = np.concatenate(frames)
        data.pair_gt = np.concatenate(gts)
        data.pair_tracker = np.concatenate(trs)
        data.pair_sim = np.concatenate(sims)
        data.pair_row = np.concatenate(rows).astype(np.int64)
        data.pair_col = np.concatenate(cols).astype(np.int64)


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
