"""Parity with TrackEval 1.3.0 on the real KITTI MOTS val ground truth and perturbed results.

Every number of the report (combined and per sequence) must equal TrackEval's: ratios to 1e-6
(in percent), counts exactly. Skips when trackeval or the real annotations are missing.
"""

from __future__ import annotations

import random

import numpy as np
import pytest
from pycocotools import mask as mask_utils
from scipy import ndimage

from segtrack.data import IGNORE, MotsObject, MotsSequence, encode_mask, read_mots_txt, read_seqmap
from segtrack.metrics import COUNT_KEYS, evaluate
from segtrack.metrics.reference import run_trackeval, trackeval_available, write_trackeval_layout

pytestmark = pytest.mark.skipif(not trackeval_available(), reason="trackeval is not installed (pip install trackeval==1.3.0)")

PERTURB_SEQS = ("0002", "0014", "0016")  # short val sequences with cars and pedestrians


def _load(kitti_mots_dir, names=None):
    entries = read_seqmap(kitti_mots_dir / "seqmaps" / "val.seqmap")
    lengths = {e.name: e.last_frame + 1 for e in entries if names is None or e.name in names}
    gt = {n: read_mots_txt(kitti_mots_dir / "instances_txt" / f"{n}.txt") for n in lengths}
    return gt, lengths


def _compare(ours: dict, ref: dict) -> None:
    assert set(ours) == set(ref)
    sections = [(cls, ours[cls], ref[cls]) for cls in ours if cls != "sequences"]
    for seq, by_cls in ref["sequences"].items():
        sections += [(f"{seq}/{cls}", ours["sequences"][seq][cls], r) for cls, r in by_cls.items()]
    for where, a, b in sections:
        assert set(a) == set(b), where
        for key in a:
            if key in COUNT_KEYS:
                assert a[key] == b[key], f"{where} {key}: segtrack {a[key]} TrackEval {b[key]}"
            else:
                assert abs(a[key] - b[key]) <= 1e-6, f"{where} {key}: segtrack {a[key]} TrackEval {b[key]}"


def _perturb(gt: dict[str, MotsSequence], kind: str, seed: int) -> dict[str, MotsSequence]:
    """Results made from ground truth: each kind hits a different part of the evaluation."""
    rng = random.Random(seed)
    out: dict[str, MotsSequence] = {}
    for name, seq in gt.items():
        objects: list[MotsObject] = []
        swap = {}
        for frame in sorted(seq.frames):
            objs = [o for o in seq.frames[frame] if o.class_id != IGNORE]
            ignore = [o for o in seq.frames[frame] if o.class_id == IGNORE]
            for o in objs:
                obj_id, class_id, rle = o.obj_id + 7, o.class_id, o.rle
                if kind == "drop" and rng.random() < 0.25:
                    continue
                if kind == "erode" and rng.random() < 0.6:
                    mask = ndimage.binary_erosion(o.decode(), iterations=rng.choice([1, 2, 4, 8]))
                    rle = encode_mask(mask)
                if kind == "swap":
                    # From frame 40 on, some tracks take over another track's id (ID switches,
                    # fragments, IDF1 losses), and a few tracks get a new id mid-way.
                    if frame >= 40 and o.obj_id % 3 == 0:
                        obj_id = swap.setdefault(o.obj_id, o.obj_id + 100000)
                    if frame % 50 == 25 and rng.random() < 0.3:
                        continue
                if kind == "class" and rng.random() < 0.2:
                    class_id = 3 - o.class_id  # car <-> pedestrian
                objects.append(MotsObject(frame, obj_id, class_id, o.height, o.width, rle))
            if kind == "ignore" and ignore and frame % 3 == 0:
                objects.extend(_ignore_predictions(seq.frames[frame], ignore[0], rng))
        out[name] = MotsSequence.from_objects(name, objects)
    return out


def _ignore_predictions(frame_objs: list[MotsObject], ignore: MotsObject, rng: random.Random) -> list[MotsObject]:
    """Predictions touching the ignore region: fully inside (dropped), about half inside and about
    a third inside (both kept as false positives), of both classes."""
    region = ignore.decode().astype(bool)
    if not any(o.class_id != IGNORE for o in frame_objs):
        return []
    occupied = mask_utils.decode(mask_utils.merge([o.rle_dict for o in frame_objs if o.class_id != IGNORE], intersect=False)).astype(bool)
    free = ~occupied
    ys, xs = np.nonzero(region)
    if ys.size < 400:
        return []
    out = []
    for k, frac in enumerate((1.0, 0.5, 0.3)):
        i = rng.randrange(ys.size)
        box = np.zeros_like(region)
        y0, x0 = max(0, ys[i] - 6), max(0, xs[i] - 6)
        box[y0 : y0 + 12, x0 : x0 + 12] = True
        inside = box & region & free
        if inside.sum() == 0:
            continue
        outside_y, outside_x = np.nonzero(free & ~region)
        n_out = int(round(inside.sum() * (1 - frac) / frac))
        pred = inside.copy()
        if n_out:
            start = rng.randrange(max(1, outside_y.size - n_out))
            pred[outside_y[start : start + n_out], outside_x[start : start + n_out]] = True
        free &= ~pred
        out.append(MotsObject(ignore.frame, 900 + k, 1 + k % 2, ignore.height, ignore.width, encode_mask(pred.astype(np.uint8))))
    return out


def test_gt_vs_itself_full_val_matches_trackeval_and_scores_100(kitti_mots_dir, tmp_path):
    gt, lengths = _load(kitti_mots_dir)
    ours = evaluate(gt, gt, lengths)
    for cls in ("car", "pedestrian"):
        for key in ("sMOTSA", "MOTSA", "MOTSP", "MODSA", "MOTSAL", "Recall", "Precision", "MTR", "HOTA", "DetA", "AssA",
                    "DetRe", "DetPr", "AssRe", "AssPr", "LocA", "OWTA", "IDF1", "IDP", "IDR"):
            assert ours[cls][key] == pytest.approx(100.0, abs=1e-9), (cls, key)
        assert ours[cls]["FP"] == ours[cls]["FN"] == ours[cls]["IDS"] == 0
        assert ours[cls]["PT"] == ours[cls]["ML"] == 0
    # Facts of the README: 8,029 car and 3,347 pedestrian masks, 151 and 68 tracks.
    assert (ours["car"]["TP"], ours["pedestrian"]["TP"]) == (8029, 3347)
    assert (ours["car"]["MT"], ours["pedestrian"]["MT"]) == (151, 68)
    ref = run_trackeval(*write_trackeval_layout(tmp_path, gt, gt), lengths)
    _compare(ours, ref)


@pytest.mark.parametrize("kind", ["drop", "erode", "swap", "class", "ignore"])
def test_perturbed_results_match_trackeval(kitti_mots_dir, tmp_path, kind):
    gt, lengths = _load(kitti_mots_dir, PERTURB_SEQS)
    results = _perturb(gt, kind, seed=len(kind))
    ours = evaluate(gt, results, lengths)
    ref = run_trackeval(*write_trackeval_layout(tmp_path, gt, results), lengths)
    _compare(ours, ref)
    # The perturbation must have had an effect, or the comparison proves little.
    assert ours["car"]["sMOTSA"] < 99.99 or ours["pedestrian"]["sMOTSA"] < 99.99
    if kind == "ignore":
        assert all(ours[c]["FP"] > 0 for c in ("car", "pedestrian"))


def test_mots_tools_rule_differs_from_trackeval_only_at_exactly_half(kitti_mots_dir):
    gt, lengths = _load(kitti_mots_dir, ("0014",))
    results = _perturb(gt, "erode", seed=3)
    a = evaluate(gt, results, lengths, iou_rule="trackeval")
    b = evaluate(gt, results, lengths, iou_rule="mots_tools")
    # The rules differ only on pairs at exactly IoU 0.5 (eroded real masks do produce a few).
    from segtrack.metrics.matching import prepare_sequence

    for cls, cid in (("car", 1), ("pedestrian", 2)):
        data = prepare_sequence(gt["0014"], results["0014"], lengths["0014"], {cls: cid})[cls]
        exact = int(np.count_nonzero(data.pair_sim == 0.5))
        assert a[cls]["TP"] - b[cls]["TP"] == exact
        assert a[cls]["FP"] - b[cls]["FP"] == -exact
