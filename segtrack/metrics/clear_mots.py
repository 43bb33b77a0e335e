"""CLEAR-MOTS on masks: TP/FP/FN, ID switches, sMOTSA, MOTSA, MOTSP, MODSA, MOTSAL, MT/PT/ML, Frag.

Definitions follow TrackEval's ``CLEAR`` metric (fields keep its names: ``MOTA`` on masks is
MOTSA, ``sMOTA`` is sMOTSA, ``MOTP`` is MOTSP):

- A frame with both ground truth and predictions is *active*. In it, ground truth and predictions
  are matched by a maximum-weight assignment over pairs at the rule's IoU threshold, where a pair
  that continues the match of the previous active frame weighs 1000 more (so tracks are kept).
- An ID switch is a match whose predicted id differs from the id last matched to that ground-truth
  track in any earlier frame. A fragmentation is a ground-truth track that starts being matched
  again after it was unmatched in the previous active frame (frames without ground truth or
  without predictions are skipped when looking back).
- MT / PT / ML: tracks matched in more than 80 % / at least 20 % / less than 20 % of their frames.

Vectorised: matches in frames where the threshold pairs form a one-to-one map are those pairs
(every assignment takes all of them); only frames with competing pairs (a mask at exactly IoU 0.5
to two others) run the Hungarian solve, in time order, with the previous active frame's matches.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from segtrack.metrics.matching import EPS, ClassSequence, conflict_frames, is_match

INTEGER_FIELDS = ("CLR_TP", "CLR_FN", "CLR_FP", "IDSW", "MT", "PT", "ML", "Frag", "CLR_Frames")
FLOAT_FIELDS = ("MOTA", "MOTP", "MODA", "CLR_Re", "CLR_Pr", "MTR", "PTR", "MLR", "sMOTA", "CLR_F1", "FP_per_frame", "MOTAL", "MOTP_sum")
SUMMED_FIELDS = INTEGER_FIELDS + ("MOTP_sum",)


def _empty_result() -> dict[str, float]:
    return {f: 0 for f in INTEGER_FIELDS + FLOAT_FIELDS}


def clear_matches(data: ClassSequence, iou_rule: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The CLEAR matches of a sequence: ``(frame, gt_id, tracker_id, iou)``, each ``[M]``, by frame."""
    cand = is_match(data.pair_sim, iou_rule)
    frame, row, col = data.pair_frame[cand], data.pair_row[cand], data.pair_col[cand]
    gt, tr, sim = data.pair_gt[cand], data.pair_tracker[cand], data.pair_sim[cand]
    conflicts = conflict_frames(frame, row, col)
    if conflicts.size == 0:
        return frame, gt, tr, sim

    gt_counts, tr_counts = data.gt_counts, data.tracker_counts
    active = np.flatnonzero((gt_counts > 0) & (tr_counts > 0))
    in_conflict = np.isin(frame, conflicts)
    keep_frame, keep_gt, keep_tr, keep_sim = [frame[~in_conflict]], [gt[~in_conflict]], [tr[~in_conflict]], [sim[~in_conflict]]
    solved: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for t in conflicts.tolist():
        # Matches of the previous active frame (solved already if it was a conflict frame).
        pos = int(np.searchsorted(active, t))
        prev_gt, prev_tr = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        if pos > 0:
            p = int(active[pos - 1])
            if p in solved:
                prev_gt, prev_tr = solved[p]
            else:
                sel = frame == p
                prev_gt, prev_tr = gt[sel], tr[sel]
        prev_of_gt = np.full(data.num_gt_ids, -1, dtype=np.int64)
        prev_of_gt[prev_gt] = prev_tr
        similarity = data.frame_similarity(t)
        gt_ids_t, tr_ids_t = data.frame_gt_ids(t), data.frame_tracker_ids(t)
        score = 1000.0 * (tr_ids_t[np.newaxis, :] == prev_of_gt[gt_ids_t][:, np.newaxis]) + similarity
        score[~is_match(similarity, iou_rule)] = 0
        rows, cols = linear_sum_assignment(-score)
        ok = score[rows, cols] > 0 + EPS
        rows, cols = rows[ok], cols[ok]
        solved[t] = (gt_ids_t[rows], tr_ids_t[cols])
        keep_frame.append(np.full(rows.size, t, dtype=np.int64))
        keep_gt.append(gt_ids_t[rows])
        keep_tr.append(tr_ids_t[cols])
        keep_sim.append(similarity[rows, cols])
    frame, gt, tr, sim = (np.concatenate(x) for x in (keep_frame, keep_gt, keep_tr, keep_sim))
    order = np.argsort(frame, kind="stable")
    return frame[order], gt[order], tr[order], sim[order]


def clear_sequence(data: ClassSequence, iou_rule: str = "trackeval") -> dict[str, float]:
    """CLEAR-MOTS of one class of one sequence (TrackEval field names, ratios as fractions)."""
    res = _empty_result()
    # Same early exits as TrackEval, whose per-sequence values they shape (e.g. MOTA 0, MLR 1).
    if data.num_tracker_dets == 0:
        res["CLR_FN"] = data.num_gt_dets
        res["ML"] = data.num_gt_ids
        res["MLR"] = 1.0
        return res
    if data.num_gt_dets == 0:
        res["CLR_FP"] = data.num_tracker_dets
        res["MLR"] = 1.0
        return res

    frame, gt, tr, sim = clear_matches(data, iou_rule)
    tp = int(frame.size)
    res["CLR_TP"] = tp
    res["CLR_FN"] = data.num_gt_dets - tp
    res["CLR_FP"] = data.num_tracker_dets - tp
    res["MOTP_sum"] = float(sim.sum())

    # Per ground-truth track, its matches in time order.
    order = np.lexsort((frame, gt))
    g_sorted, t_sorted, f_sorted = gt[order], tr[order], frame[order]
    same_track = g_sorted[1:] == g_sorted[:-1]
    res["IDSW"] = int(np.count_nonzero(same_track & (t_sorted[1:] != t_sorted[:-1])))
    # Fragments: a gap between consecutive matches, counted in active frames.
    gt_counts, tr_counts = data.gt_counts, data.tracker_counts
    active_rank = np.cumsum((gt_counts > 0) & (tr_counts > 0)) - 1
    rank = active_rank[f_sorted]
    res["Frag"] = int(np.count_nonzero(same_track & (rank[1:] - rank[:-1] > 1)))

    gt_id_count = np.bincount(data.all_gt_ids(), minlength=data.num_gt_ids).astype(float)
    gt_matched_count = np.bincount(gt, minlength=data.num_gt_ids).astype(float)
    present = gt_id_count > 0
    tracked_ratio = gt_matched_count[present] / gt_id_count[present]
    res["MT"] = int(np.sum(np.greater(tracked_ratio, 0.8)))
    res["PT"] = int(np.sum(np.greater_equal(tracked_ratio, 0.2))) - res["MT"]
    res["ML"] = data.num_gt_ids - res["MT"] - res["PT"]
    res["CLR_Frames"] = data.num_timesteps
    return compute_final_fields(res)


def combine_sequences(all_res: dict[str, dict[str, float]]) -> dict[str, float]:
    """Sum the counts of several sequences and recompute the ratios."""
    res = _empty_result()
    for f in SUMMED_FIELDS:
        res[f] = sum(r[f] for r in all_res.values())
    return compute_final_fields(res)


def compute_final_fields(res: dict[str, float]) -> dict[str, float]:
    """Ratios from counts (TrackEval's formulas; denominators clamped at 1)."""
    num_gt_ids = res["MT"] + res["ML"] + res["PT"]
    gt_dets = res["CLR_TP"] + res["CLR_FN"]
    res["MTR"] = res["MT"] / max(1.0, num_gt_ids)
    res["MLR"] = res["ML"] / max(1.0, num_gt_ids)
    res["PTR"] = res["PT"] / max(1.0, num_gt_ids)
    res["CLR_Re"] = res["CLR_TP"] / max(1.0, gt_dets)
    res["CLR_Pr"] = res["CLR_TP"] / max(1.0, res["CLR_TP"] + res["CLR_FP"])
    res["MODA"] = (res["CLR_TP"] - res["CLR_FP"]) / max(1.0, gt_dets)
    res["MOTA"] = (res["CLR_TP"] - res["CLR_FP"] - res["IDSW"]) / max(1.0, gt_dets)
    res["MOTP"] = res["MOTP_sum"] / max(1.0, res["CLR_TP"])
    res["sMOTA"] = (res["MOTP_sum"] - res["CLR_FP"] - res["IDSW"]) / max(1.0, gt_dets)
    res["CLR_F1"] = res["CLR_TP"] / max(1.0, res["CLR_TP"] + 0.5 * res["CLR_FN"] + 0.5 * res["CLR_FP"])
    res["FP_per_frame"] = res["CLR_FP"] / max(1.0, res["CLR_Frames"])
    log_idsw = float(np.log10(res["IDSW"])) if res["IDSW"] > 0 else res["IDSW"]
    res["MOTAL"] = (res["CLR_TP"] - res["CLR_FP"] - log_idsw) / max(1.0, gt_dets)
    return res
