"""Identity metrics (Ristani et al., 2016): IDF1, IDP, IDR with IDTP, IDFP, IDFN.

Each ground-truth track is paired with at most one predicted track for the whole sequence so that
the number of frames where the pair matches (mask IoU at the 0.5 threshold) is maximal; IDTP is
that number. TrackEval solves the same optimum on an ``(G+P) x (G+P)`` cost matrix of FN + FP; its
value depends only on the best total overlap, so a ``G x P`` maximum-weight assignment gives the
same counts.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from segtrack.metrics.matching import ClassSequence, is_match_identity

INTEGER_FIELDS = ("IDTP", "IDFN", "IDFP")
FLOAT_FIELDS = ("IDF1", "IDR", "IDP")


def identity_sequence(data: ClassSequence, iou_rule: str = "trackeval") -> dict[str, float]:
    """IDF1/IDP/IDR of one class of one sequence (fractions) and their counts."""
    res: dict[str, float] = {f: 0 for f in FLOAT_FIELDS + INTEGER_FIELDS}
    if data.num_tracker_dets == 0:
        res["IDFN"] = data.num_gt_dets
        return res
    if data.num_gt_dets == 0:
        res["IDFP"] = data.num_tracker_dets
        return res
    ok = is_match_identity(data.pair_sim, iou_rule)
    overlap = np.zeros((data.num_gt_ids, data.num_tracker_ids))
    np.add.at(overlap, (data.pair_gt[ok], data.pair_tracker[ok]), 1.0)
    rows, cols = linear_sum_assignment(-overlap)
    idtp = int(round(overlap[rows, cols].sum()))
    res["IDTP"] = idtp
    res["IDFN"] = data.num_gt_dets - idtp
    res["IDFP"] = data.num_tracker_dets - idtp
    return compute_final_fields(res)


def combine_sequences(all_res: dict[str, dict[str, float]]) -> dict[str, float]:
    res: dict[str, float] = {f: 0 for f in FLOAT_FIELDS + INTEGER_FIELDS}
    for f in INTEGER_FIELDS:
        res[f] = sum(r[f] for r in all_res.values())
    return compute_final_fields(res)


def compute_final_fields(res: dict[str, float]) -> dict[str, float]:
    res["IDR"] = res["IDTP"] / max(1.0, res["IDTP"] + res["IDFN"])
    res["IDP"] = res["IDTP"] / max(1.0, res["IDTP"] + res["IDFP"])
    res["IDF1"] = res["IDTP"] / max(1.0, res["IDTP"] + 0.5 * res["IDFP"] + 0.5 * res["IDFN"])
    return res
