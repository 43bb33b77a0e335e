"""CLEAR-MOT and HOTA on 3D positions, through the mask metrics of :mod:`segtrack.metrics`.

A ground-truth object and a track output of one frame are compared by their 3D distance ``d``
turned into the similarity ``s = max(0, 1 - d / (2 * threshold))``: the CLEAR metrics' match at
``s >= 0.5`` is then ``d <= threshold`` (2 m), and HOTA's alpha grid runs over distances from
0.1 x to 1.9 x the threshold. Everything else (assignment, ID switches, association scores) is
the mask metrics' code, unchanged.
"""

from __future__ import annotations

import numpy as np

from segtrack.metrics import clear_mots, hota
from segtrack.metrics.matching import ClassSequence

MATCH_DISTANCE = 2.0


class Sequence3D:
    """Per-frame ground truth and tracker outputs of one class of one sequence."""

    def __init__(self, name: str, class_name: str, num_timesteps: int) -> None:
        self.name, self.class_name, self.num_timesteps = name, class_name, num_timesteps
        self.gt: dict[int, tuple[list[int], list[np.ndarray]]] = {}
        self.tracks: dict[int, tuple[list[int], list[np.ndarray]]] = {}

    def add_gt(self, frame: int, obj_id: int, position: np.ndarray) -> None:
        ids, pos = self.gt.setdefault(frame, ([], []))
        ids.append(obj_id)
        pos.append(np.asarray(position, dtype=np.float64))

    def add_track(self, frame: int, track_id: int, position: np.ndarray) -> None:
        ids, pos = self.tracks.setdefault(frame, ([], []))
        ids.append(track_id)
        pos.append(np.asarray(position, dtype=np.float64))

    def class_sequence(self, threshold: float = MATCH_DISTANCE) -> ClassSequence:
        gt_frame, gt_raw, tr_frame, tr_raw = [], [], [], []
        pf, pg, pt, ps, pr, pc = [], [], [], [], [], []
        for t in range(self.num_timesteps):
            g_ids, g_pos = self.gt.get(t, ([], []))
            p_ids, p_pos = self.tracks.get(t, ([], []))
            g_start, p_start = len(gt_raw), len(tr_raw)
            gt_frame += [t] * len(g_ids)
            gt_raw += g_ids
            tr_frame += [t] * len(p_ids)
            tr_raw += p_ids
            if g_ids and p_ids:
                d = np.linalg.norm(np.stack(g_pos)[:, None, :] - np.stack(p_pos)[None, :, :], axis=2)
                sim = np.maximum(0.0, 1.0 - d / (2.0 * threshold))
                rows, cols = np.nonzero(sim > 0)
                pf.append(np.full(rows.size, t))
                pr.append(rows)
                pc.append(cols)
                pg.append(g_start + rows)
                pt.append(p_start + cols)
                ps.append(sim[rows, cols])
        gt_id, n_gt = _relabel(np.array(gt_raw, dtype=np.int64))
        tr_id, n_tr = _relabel(np.array(tr_raw, dtype=np.int64))

        def cat(parts: list[np.ndarray], dtype: type) -> np.ndarray:
            return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype=dtype)

        pair_gt_idx, pair_tr_idx = cat(pg, np.int64), cat(pt, np.int64)
        return ClassSequence(
            name=self.name,
            class_name=self.class_name,
            num_timesteps=self.num_timesteps,
            gt_frame=np.array(gt_frame, dtype=np.int64),
            gt_id=gt_id,
            tracker_frame=np.array(tr_frame, dtype=np.int64),
            tracker_id=tr_id,
            num_gt_ids=n_gt,
            num_tracker_ids=n_tr,
            pair_frame=cat(pf, np.int64),
            pair_gt=gt_id[pair_gt_idx] if pair_gt_idx.size else pair_gt_idx,
            pair_tracker=tr_id[pair_tr_idx] if pair_tr_idx.size else pair_tr_idx,
            pair_sim=cat(ps, np.float64),
            pair_row=cat(pr, np.int64),
            pair_col=cat(pc, np.int64),
        )


def _relabel(ids: np.ndarray) -> tuple[np.ndarray, int]:
    if ids.size == 0:
        return np.zeros(0, dtype=np.int64), 0
    unique, inverse = np.unique(ids, return_inverse=True)
    return inverse.astype(np.int64).reshape(-1), int(unique.size)


def score_sequences(sequences: list[Sequence3D], threshold: float = MATCH_DISTANCE) -> dict:
    """``{MOTA, MOTP_m, IDS, HOTA, AssA, DetA, TP, FN, FP}`` combined over ``sequences`` (one class)."""
    clear, hotas = {}, {}
    for k, seq in enumerate(sequences):
        data = seq.class_sequence(threshold)
        clear[k] = clear_mots.clear_sequence(data)
        hotas[k] = hota.hota_sequence(data)
    c = clear_mots.combine_sequences(clear)
    h = hota.combine_sequences(hotas)
    # MOTP on similarities back to metres: s = 1 - d / (2 * threshold).
    motp_m = (1.0 - c["MOTP"]) * 2.0 * threshold if c["CLR_TP"] else float("nan")
    return {
        "MOTA": float(c["MOTA"]),
        "MOTP_m": float(motp_m),
        "IDS": int(c["IDSW"]),
        "HOTA": float(np.mean(h["HOTA"])),
        "AssA": float(np.mean(h["AssA"])),
        "DetA": float(np.mean(h["DetA"])),
        "TP": int(c["CLR_TP"]),
        "FN": int(c["CLR_FN"]),
        "FP": int(c["CLR_FP"]),
    }
