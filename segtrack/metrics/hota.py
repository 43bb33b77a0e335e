"""HOTA (Luiten et al., IJCV 2021) on masks: HOTA, DetA, AssA, DetRe, DetPr, AssRe, AssPr, LocA, OWTA.

As in TrackEval: every pair of ids gets a global alignment score (their soft Jaccard over the whole
sequence); in each frame, masks are matched by a maximum-weight assignment on alignment x IoU, and
for each alpha in 0.05, 0.10, ..., 0.95 the matched pairs with IoU >= alpha are the true positives.
Values are arrays over alpha; reports give their mean.

Vectorised: in a frame where every mask overlaps at most one mask of the other side, each pair's
normalised IoU is exactly 1.0 and the assignment takes every overlapping pair, so only frames
with a mask that overlaps several others go through the per-frame matrix and Hungarian solve,
computed as TrackEval computes them (same float operations, so ties break the same way).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from segtrack.metrics.matching import EPS, ClassSequence, conflict_frames

ALPHAS = np.arange(0.05, 0.99, 0.05)
INTEGER_ARRAY_FIELDS = ("HOTA_TP", "HOTA_FN", "HOTA_FP")
FLOAT_ARRAY_FIELDS = ("HOTA", "DetA", "AssA", "DetRe", "DetPr", "AssRe", "AssPr", "LocA", "OWTA")
FLOAT_FIELDS = ("HOTA(0)", "LocA(0)", "HOTALocA(0)")


def _empty_result() -> dict:
    res: dict = {f: np.zeros(len(ALPHAS)) for f in FLOAT_ARRAY_FIELDS + INTEGER_ARRAY_FIELDS}
    for f in FLOAT_FIELDS:
        res[f] = 0
    return res


def hota_sequence(data: ClassSequence) -> dict:
    """HOTA of one class of one sequence: arrays ``[19]`` over alpha (fractions)."""
    res = _empty_result()
    n_alpha = len(ALPHAS)
    if data.num_tracker_dets == 0 or data.num_gt_dets == 0:
        if data.num_tracker_dets == 0:
            res["HOTA_FN"] = data.num_gt_dets * np.ones(n_alpha)
        else:
            res["HOTA_FP"] = data.num_tracker_dets * np.ones(n_alpha)
        res["LocA"] = np.ones(n_alpha)
        res["LocA(0)"] = 1.0
        return res

    n_gt, n_tr = data.num_gt_ids, data.num_tracker_ids
    frame, row, col = data.pair_frame, data.pair_row, data.pair_col
    pg, pt, ps = data.pair_gt, data.pair_tracker, data.pair_sim
    conflicts = conflict_frames(frame, row, col)
    in_conflict = np.isin(frame, conflicts)

    # Soft matches: normalised IoU is 1.0 for a pair alone in its row and column.
    sim_iou = np.ones(ps.size)
    similarities: dict[int, np.ndarray] = {}  # conflict frame -> its IoU matrix
    if conflicts.size:
        conflict_idx = np.flatnonzero(in_conflict)
        starts = np.flatnonzero(np.concatenate(([True], frame[conflict_idx][1:] != frame[conflict_idx][:-1])))
        bounds = np.append(starts, conflict_idx.size)
        for k, t in enumerate(frame[conflict_idx][starts].tolist()):
            idx = conflict_idx[bounds[k] : bounds[k + 1]]
            similarity = similarities[t] = data.frame_similarity(t)
            denom = similarity.sum(0)[np.newaxis, :] + similarity.sum(1)[:, np.newaxis] - similarity
            sim_iou[idx] = similarity[row[idx], col[idx]] / denom[row[idx], col[idx]]
    potential = np.zeros((n_gt, n_tr))
    np.add.at(potential, (pg, pt), sim_iou)  # in frame order, as TrackEval accumulates
    gt_id_count = np.bincount(data.all_gt_ids(), minlength=n_gt).astype(float)[:, np.newaxis]
    tr_id_count = np.bincount(data.all_tracker_ids(), minlength=n_tr).astype(float)[np.newaxis, :]
    alignment = potential / (gt_id_count + tr_id_count - potential)

    # Matches: every overlapping pair outside conflict frames, the Hungarian choice inside.
    m_gt, m_tr, m_sim = [pg[~in_conflict]], [pt[~in_conflict]], [ps[~in_conflict]]
    for t in conflicts.tolist():
        similarity = similarities[t]
        gt_ids_t, tr_ids_t = data.frame_gt_ids(t), data.frame_tracker_ids(t)
        score = alignment[gt_ids_t[:, np.newaxis], tr_ids_t[np.newaxis, :]] * similarity
        rows, cols = linear_sum_assignment(-score)
        ok = similarity[rows, cols] > 0
        m_gt.append(gt_ids_t[rows[ok]])
        m_tr.append(tr_ids_t[cols[ok]])
        m_sim.append(similarity[rows[ok], cols[ok]])
    mg, mt, msim = np.concatenate(m_gt), np.concatenate(m_tr), np.concatenate(m_sim)

    passes = msim[np.newaxis, :] >= ALPHAS[:, np.newaxis] - EPS  # [A, M]
    tp = passes.sum(axis=1).astype(float)
    res["HOTA_TP"] = tp
    res["HOTA_FN"] = data.num_gt_dets - tp
    res["HOTA_FP"] = data.num_tracker_dets - tp
    loc_sum = (passes * msim[np.newaxis, :]).sum(axis=1)

    key = mg * n_tr + mt
    uniq, inverse = np.unique(key, return_inverse=True)
    gc = gt_id_count[uniq // n_tr, 0]
    tc = tr_id_count[0, uniq % n_tr]
    for a in range(len(ALPHAS)):
        mc = np.bincount(inverse[passes[a]], minlength=uniq.size).astype(float)
        denom_tp = max(1.0, tp[a])
        res["AssA"][a] = np.sum(mc * (mc / np.maximum(1, gc + tc - mc))) / denom_tp
        res["AssRe"][a] = np.sum(mc * (mc / np.maximum(1, gc))) / denom_tp
        res["AssPr"][a] = np.sum(mc * (mc / np.maximum(1, tc))) / denom_tp
    res["LocA"] = np.maximum(1e-10, loc_sum) / np.maximum(1e-10, tp)
    return compute_final_fields(res)


def combine_sequences(all_res: dict[str, dict]) -> dict:
    """Sum TP/FN/FP over sequences; association and localisation averaged weighted by TP."""
    res = _empty_result()
    values = list(all_res.values())
    for f in INTEGER_ARRAY_FIELDS:
        res[f] = sum(r[f] for r in values)
    for f in ("AssRe", "AssPr", "AssA"):
        res[f] = sum(r[f] * r["HOTA_TP"] for r in values) / np.maximum(1.0, res["HOTA_TP"])
    loc_weighted = sum(r["LocA"] * r["HOTA_TP"] for r in values)
    res["LocA"] = np.maximum(1e-10, loc_weighted) / np.maximum(1e-10, res["HOTA_TP"])
    return compute_final_fields(res)


def compute_final_fields(res: dict) -> dict:
    res["DetRe"] = res["HOTA_TP"] / np.maximum(1, res["HOTA_TP"] + res["HOTA_FN"])
    res["DetPr"] = res["HOTA_TP"] / np.maximum(1, res["HOTA_TP"] + res["HOTA_FP"])
    res["DetA"] = res["HOTA_TP"] / np.maximum(1, res["HOTA_TP"] + res["HOTA_FN"] + res["HOTA_FP"])
    res["HOTA"] = np.sqrt(res["DetA"] * res["AssA"])
    res["OWTA"] = np.sqrt(res["DetRe"] * res["AssA"])
    res["HOTA(0)"] = res["HOTA"][0]
    res["LocA(0)"] = res["LocA"][0]
    res["HOTALocA(0)"] = res["HOTA(0)"] * res["LocA(0)"]
    return res
