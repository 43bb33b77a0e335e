"""The one validation path shared by the data layer and the evaluator, and the vectorised IoU.

- ``decode_rle_counts`` against pycocotools (pixels, areas) and the scalar reference (reasons).
- ``prepare_sequence``'s interval-based IoU and ignore filter against pycocotools, frame by frame.
- Messages of ``validate_sequence`` as ``segtrack eval`` reports them (role, file numbering).
"""

from __future__ import annotations

import numpy as np
import pytest
from pycocotools import mask as mask_utils

from segtrack.data import IGNORE, MotsFormatError, MotsObject, MotsSequence, encode_mask, write_mots_txt, write_seqmap
from segtrack.data.coco_rle import decode_rles
from segtrack.data.seqmap import SeqmapEntry
from segtrack.data.rle_counts import MAX_RUN_CHARS, decode_rle_counts, rle_counts_total
from segtrack.data.sequence_masks import SequenceMasks
from segtrack.data.validation import validate_sequence
from segtrack.metrics import evaluate, evaluate_dirs
from segtrack.metrics.matching import EPS, is_match, prepare_sequence

H, W = 24, 40


def _label_map(rng: np.random.Generator, num: int, h: int = H, w: int = W) -> np.ndarray:
    """``int [h, w]`` map of ``num`` painted rectangles (0 = background); later ones cover earlier."""
    labels = np.zeros((h, w), dtype=np.int64)
    for k in range(1, num + 1):
        y0, x0 = rng.integers(0, h - 2), rng.integers(0, w - 2)
        labels[y0 : y0 + rng.integers(2, h // 2), x0 : x0 + rng.integers(2, w // 2)] = k
    return labels


def _objects(labels: np.ndarray, frame: int, classes: list[int], id_base: int) -> list[MotsObject]:
    out = []
    for k, cls in enumerate(classes, start=1):
        mask = (labels == k).astype(np.uint8)
        if mask.any():
            obj_id = 10000 if cls == IGNORE else id_base + k
            out.append(MotsObject(frame, obj_id, cls, labels.shape[0], labels.shape[1], encode_mask(mask)))
    return out


def test_decode_matches_pycocotools_pixels_and_areas() -> None:
    rng = np.random.default_rng(0)
    masks = [np.zeros((H, W), np.uint8), np.ones((H, W), np.uint8)]
    masks += [(rng.random((H, W)) < p).astype(np.uint8) for p in (0.02, 0.5, 0.97)]
    masks += [(_label_map(rng, 3) > 0).astype(np.uint8) for _ in range(6)]
    big = np.zeros((300, 700), np.uint8)  # long runs: values needing 3-4 characters
    big[5:290, 3:650] = 1
    big[100:101, 200:201] = 0
    strings = [encode_mask(m) for m in masks] + [encode_mask(big)]
    decoded = decode_rle_counts(strings)
    assert all(p is None for p in decoded.problems)
    sizes = [m.shape for m in masks] + [big.shape]
    assert decoded.totals.tolist() == [h * w for h, w in sizes]
    assert any(len(s) > 8 for s in strings)  # multi-character runs were exercised
    for i, (s, (h, w)) in enumerate(zip(strings, sizes)):
        flat = decode_rles([{"size": [h, w], "counts": s.encode()}])[:, :, 0].ravel(order="F")
        ours = np.zeros(h * w, np.uint8)
        sel = decoded.fg_owner == i
        for a, b in zip(decoded.fg_start[sel], decoded.fg_end[sel]):
            assert ours[a:b].sum() == 0  # intervals of one mask never overlap
            ours[a:b] = 1
        assert np.array_equal(ours, flat), i
    rles = [{"size": [h, w], "counts": s.encode()} for s, (h, w) in zip(strings, sizes)]
    assert decoded.areas().tolist() == [int(mask_utils.area(r)) for r in rles]


def test_decode_gives_a_reason_per_bad_string_and_keeps_good_ones() -> None:
    good = encode_mask((_label_map(np.random.default_rng(1), 2) > 0).astype(np.uint8))
    long_run = "0" + "P" * MAX_RUN_CHARS + "1"  # a run of MAX_RUN_CHARS + 1 characters
    negative = "000" + chr(48 + 0x1F)  # run 3 = run 1 + (-1) = -1
    strings = [good, "ab\x7f", "0o", "é1", negative, long_run, good, ""]
    d = decode_rle_counts(strings)
    assert d.problems[0] is None and d.problems[6] is None and d.problems[7] is None
    assert d.totals[0] == d.totals[6] == H * W and d.totals[7] == 0
    assert "invalid character '\\x7f'" in d.problems[1]
    assert "ends inside a run" in d.problems[2]
    assert "non-ASCII" in d.problems[3]
    assert d.problems[4] == "RLE string decodes to a negative run length"
    with pytest.raises(ValueError, match="negative"):
        rle_counts_total(negative)
    assert f"more than {MAX_RUN_CHARS} characters" in d.problems[5]


def _random_pair(seed: int, frames: int = 6) -> tuple[MotsSequence, MotsSequence]:
    rng = np.random.default_rng(seed)
    gt_objs: list[MotsObject] = []
    res_objs: list[MotsObject] = []
    for t in range(frames):
        classes = [IGNORE] + [int(c) for c in rng.integers(1, 3, size=5)]
        gt_objs += _objects(_label_map(rng, len(classes)), t, classes, 1000)
        # Results: shifted copies of some ground-truth masks plus random boxes, disjoint.
        res_labels = np.zeros((H, W), np.int64)
        res_classes: list[int] = []
        for o in gt_objs:
            if o.frame == t and o.class_id != IGNORE and rng.random() < 0.8:
                m = np.roll(o.decode().astype(bool), (int(rng.integers(-2, 3)), int(rng.integers(-3, 4))), axis=(0, 1))
                res_classes.append(o.class_id if rng.random() < 0.9 else 3 - o.class_id)
                res_labels[m & (res_labels == 0)] = len(res_classes)
        for _ in range(3):
            y0, x0 = rng.integers(0, H - 4), rng.integers(0, W - 4)
            box = np.zeros((H, W), bool)
            box[y0 : y0 + 5, x0 : x0 + 6] = True
            res_classes.append(int(rng.integers(1, 3)))
            res_labels[box & (res_labels == 0)] = len(res_classes)
        res_objs += _objects(res_labels, t, res_classes, 0)
    return MotsSequence.from_objects("s", gt_objs), MotsSequence.from_objects("s", res_objs)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("iou_rule", ["trackeval", "mots_tools"])
def test_interval_iou_and_ignore_filter_equal_pycocotools(seed: int, iou_rule: str) -> None:
    gt, res = _random_pair(seed)
    frames = 6
    prepared = prepare_sequence(gt, res, frames, {"car": 1, "pedestrian": 2}, iou_rule)
    dropped = 0
    for cls_name, cid in (("car", 1), ("pedestrian", 2)):
        data = prepared[cls_name]
        for t in range(frames):
            g = [o for o in gt.frames.get(t, []) if o.class_id == cid]
            p = [o for o in res.frames.get(t, []) if o.class_id == cid]
            ignore = [o.rle_dict for o in gt.frames.get(t, []) if o.class_id == IGNORE]
            iou = np.asarray(mask_utils.iou([o.rle_dict for o in g], [o.rle_dict for o in p], [0] * len(p))).reshape(len(g), len(p))
            keep = np.ones(len(p), dtype=bool)
            if ignore and p:
                ioa = np.asarray(mask_utils.iou([o.rle_dict for o in p], [mask_utils.merge(ignore, intersect=False)], [1])).ravel()
                keep = ~((ioa > 0.5 + EPS) & ~is_match(iou, iou_rule).any(axis=0))
            dropped += int((~keep).sum())
            sim = data.frame_similarity(t)
            assert sim.shape == (len(g), int(keep.sum()))
            # Exactly equal: both divide the same integer pixel counts in float64.
            assert np.array_equal(sim, iou[:, keep]), (cls_name, t)
            assert len(data.frame_gt_ids(t)) == len(g) and len(data.frame_tracker_ids(t)) == int(keep.sum())
        assert np.all(data.pair_sim > 0) and np.all(np.diff(data.pair_frame) >= 0)
    if seed == 0:
        assert dropped > 0  # the ignore filter was exercised


def test_validation_is_shared_and_messages_name_role_and_file_numbering(tmp_path) -> None:
    mask = np.zeros((H, W), np.uint8)
    mask[:4, :4] = 1
    other = np.zeros((H, W), np.uint8)
    other[2:6, 2:6] = 1
    gt = [MotsObject(0, 1001, 1, H, W, encode_mask(mask)), MotsObject(1, 1001, 1, H, W, encode_mask(mask))]
    # MOTSChallenge numbering: frames 1..2 on disk; an overlap in file frame 2.
    res = [MotsObject(1, 5, 1, H, W, encode_mask(mask)), MotsObject(1, 6, 1, H, W, encode_mask(other))]
    write_mots_txt(tmp_path / "gt" / "s.txt", gt, frame_base=1)
    write_mots_txt(tmp_path / "res" / "s.txt", res, frame_base=1)
    write_seqmap(tmp_path / "m.seqmap", [SeqmapEntry("s", 1, 2)])
    with pytest.raises(MotsFormatError) as err:
        evaluate_dirs(tmp_path / "gt", tmp_path / "res", tmp_path / "m.seqmap", frame_base=1, workers=1)
    assert str(err.value) == (
        f"{tmp_path / 'res' / 's.txt'}:2: results: frame 2: masks of objects 5 and 6 overlap; masks in a frame must be disjoint"
    )
    # Results of another image size than the ground truth.
    wrong = [MotsObject(0, 5, 1, H + 1, W, encode_mask(np.zeros((H + 1, W), np.uint8)))]
    with pytest.raises(MotsFormatError, match=rf"results: frame 0 object 5: image size {H + 1}x{W} differs from {H}x{W}, the ground truth's"):
        evaluate({"s": MotsSequence.from_objects("s", gt)}, {"s": MotsSequence.from_objects("s", wrong)}, {"s": 2})
    # A broken RLE string in the ground truth.
    bad = [MotsObject(0, 1001, 1, H, W, "0o")]
    with pytest.raises(MotsFormatError, match="ground truth: frame 0 object 1001: RLE string ends inside a run"):
        evaluate({"s": MotsSequence.from_objects("s", bad)}, {"s": MotsSequence(name="s")}, {"s": 2})
    # In-memory frames below 0.
    neg = [MotsObject(-1, 5, 1, H, W, encode_mask(mask))]
    with pytest.raises(MotsFormatError, match="frame -1 is before the first of the sequence's 2 frames"):
        evaluate({"s": MotsSequence.from_objects("s", gt)}, {"s": MotsSequence.from_objects("s", neg)}, {"s": 2})


def test_validate_sequence_returns_reusable_masks() -> None:
    gt, res = _random_pair(3, frames=3)
    masks = validate_sequence(gt, num_frames=3)
    assert isinstance(masks, SequenceMasks) and len(masks) == len(gt)
    assert masks.image_size == (H, W)
    assert masks.areas().tolist() == [int(mask_utils.area(o.rle_dict)) for o in gt.objects()]
    start, end, owner = masks.sorted_intervals()
    assert np.all(start[1:] >= end[:-1])  # disjoint and sorted on the frame-after-frame axis
    assert validate_sequence(gt, num_frames=3, masks=masks) is masks


def test_process_pool_gives_the_same_report(tmp_path) -> None:
    names = ["a", "b", "c"]
    entries = []
    for k, name in enumerate(names):
        gt, res = _random_pair(10 + k, frames=4)
        write_mots_txt(tmp_path / "gt" / f"{name}.txt", gt)
        write_mots_txt(tmp_path / "res" / f"{name}.txt", res)
        entries.append(SeqmapEntry(name, 0, 3))
    write_seqmap(tmp_path / "m.seqmap", entries)
    one = evaluate_dirs(tmp_path / "gt", tmp_path / "res", tmp_path / "m.seqmap", workers=1)
    two = evaluate_dirs(tmp_path / "gt", tmp_path / "res", tmp_path / "m.seqmap", workers=2)
    assert one == two
    assert one["car"]["TP"] > 0 and one["car"]["FP"] > 0 and one["car"]["sMOTSA"] < 100
