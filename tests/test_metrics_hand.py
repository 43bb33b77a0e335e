"""Hand-computed cases on tiny 4x8 frames, and input errors of ``segtrack eval``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from segtrack.cli import main
from segtrack.data import MotsFormatError, MotsObject, MotsSequence, encode_mask, write_mots_txt, write_seqmap
from segtrack.data.seqmap import SeqmapEntry
from segtrack.data.rle_counts import decode_rle_counts
from segtrack.metrics import evaluate

H, W = 4, 8


def box(x0: int, x1: int, y0: int = 0, y1: int = H) -> np.ndarray:
    m = np.zeros((H, W), dtype=np.uint8)
    m[y0:y1, x0:x1] = 1
    return m


def obj(frame: int, obj_id: int, mask: np.ndarray, cls: int = 1) -> MotsObject:
    return MotsObject(frame, obj_id, cls, H, W, encode_mask(mask))


def score(gt_objs, res_objs, frames: int, **kw) -> dict:
    gt = {"s": MotsSequence.from_objects("s", gt_objs)}
    res = {"s": MotsSequence.from_objects("s", res_objs)}
    return evaluate(gt, res, {"s": frames}, classes=("car",), **kw)["car"]


def test_perfect_match():
    r = score([obj(0, 1001, box(0, 4)), obj(1, 1001, box(0, 4))], [obj(0, 5, box(0, 4)), obj(1, 5, box(0, 4))], 2)
    assert (r["TP"], r["FP"], r["FN"], r["IDS"]) == (2, 0, 0, 0)
    assert r["sMOTSA"] == r["MOTSA"] == r["HOTA"] == r["IDF1"] == 100.0


def test_no_match():
    # GT covers columns 0-3, the prediction 4-7: IoU 0.
    r = score([obj(0, 1001, box(0, 4))], [obj(0, 5, box(4, 8))], 1)
    assert (r["TP"], r["FP"], r["FN"]) == (0, 1, 1)
    assert r["MOTSA"] == pytest.approx(100 * (1 - 2 / 1))  # 1 - (FN + FP) / |GT| = -100
    assert r["HOTA"] == 0.0 and r["IDF1"] == 0.0 and r["ML"] == 1


def test_one_id_switch_and_partial_iou():
    # Frame 0: IoU 1; frame 1: prediction covers 3 of 4 GT columns (IoU 0.75) with a new id.
    gt = [obj(0, 1001, box(0, 4)), obj(1, 1001, box(0, 4))]
    res = [obj(0, 5, box(0, 4)), obj(1, 6, box(0, 3))]
    r = score(gt, res, 2)
    assert (r["TP"], r["IDS"]) == (2, 1)
    assert r["MOTSP"] == pytest.approx(100 * 1.75 / 2)
    assert r["sMOTSA"] == pytest.approx(100 * (1.75 - 0 - 1) / 2)
    assert r["MOTSA"] == pytest.approx(100 * (1 - 1 / 2))
    assert r["IDF1"] == pytest.approx(100 * 1 / (1 + 0.5 + 0.5))  # IDTP 1, IDFP 1, IDFN 1


def test_fragment_is_counted_once_per_gap():
    gt = [obj(t, 1001, box(0, 4)) for t in range(4)] + [obj(t, 1002, box(4, 8)) for t in range(4)]
    # Track 1001 is missed in frame 1 while another object is tracked there (an active frame).
    res = [obj(t, 5, box(0, 4)) for t in (0, 2, 3)] + [obj(t, 6, box(4, 8)) for t in range(4)]
    r = score(gt, res, 4)
    assert (r["Frag"], r["FN"], r["IDS"], r["MT"]) == (1, 1, 0, 1)


def test_prediction_in_ignore_region_is_dropped_and_half_inside_is_kept():
    ignore = MotsObject(0, 10000, 10, H, W, encode_mask(box(4, 8)))
    gt = [obj(0, 1001, box(0, 2)), ignore]
    inside = obj(0, 7, box(5, 8))  # IoA 1: dropped
    r = score(gt, [obj(0, 5, box(0, 2)), inside], 1)
    assert (r["TP"], r["FP"]) == (1, 0)
    half = obj(0, 8, box(3, 5))  # IoA exactly 0.5: kept as a false positive (needs > 0.5)
    r = score(gt, [obj(0, 5, box(0, 2)), half], 1)
    assert (r["TP"], r["FP"]) == (1, 1)


def test_iou_exactly_half_under_both_rules():
    gt = [obj(0, 1001, box(0, 4))]
    res = [obj(0, 5, box(0, 2))]  # IoU = 8 / 16 = 0.5
    te = score(gt, res, 1, iou_rule="trackeval")
    mt = score(gt, res, 1, iou_rule="mots_tools")
    assert (te["TP"], te["FP"], te["FN"]) == (1, 0, 0)
    assert te["sMOTSA"] == pytest.approx(50.0)
    assert (mt["TP"], mt["FP"], mt["FN"]) == (0, 1, 1)
    assert te["IDF1"] == 100.0 and mt["IDF1"] == 0.0


def test_rle_totals_flags_bad_strings():
    good = encode_mask(box(1, 3))
    decoded = decode_rle_counts([good, good[:-1] + "\x7f", "", good + "3"])
    totals, problems = decoded.totals, decoded.problems
    assert totals[0] == H * W and problems[0] is None
    assert problems[1] is not None and totals[2] == 0 and totals[3] != H * W


def _write(tmp_path, gt_objs, res_objs, frames=2):
    write_mots_txt(tmp_path / "gt" / "s.txt", gt_objs)
    (tmp_path / "res").mkdir(exist_ok=True)
    if res_objs is not None:
        write_mots_txt(tmp_path / "res" / "s.txt", res_objs)
    write_seqmap(tmp_path / "map.seqmap", [SeqmapEntry("s", 0, frames - 1)])
    return ["eval", "--gt", str(tmp_path / "gt"), "--results", str(tmp_path / "res"), "--seqmap", str(tmp_path / "map.seqmap")]


def test_cli_json_and_errors(tmp_path, capsys):
    gt = [obj(0, 1001, box(0, 4)), obj(1, 1001, box(0, 4))]
    args = _write(tmp_path, gt, [obj(0, 5, box(0, 4))])
    assert main(args + ["--json", "--classes", "car", "--output", str(tmp_path / "r.json")]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["car"]["TP"] == 1 and report["car"]["FN"] == 1 and report["sequences"]["s"]["car"]["TP"] == 1
    assert json.loads((tmp_path / "r.json").read_text()) == report

    # Overlapping masks in a results file: file, frame and ids named, exit status 2.
    args = _write(tmp_path, gt, [obj(0, 5, box(0, 4)), obj(0, 6, box(2, 6))])
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "s.txt:2" in err and "frame 0" in err and "5 and 6" in err
    # Duplicate id in a frame.
    args = _write(tmp_path, gt, [obj(1, 5, box(0, 2)), obj(1, 5, box(4, 6))])
    assert main(args) == 2 and "object id(s) 5" in capsys.readouterr().err
    # Frame beyond the sequence length (2 frames: 0..1).
    args = _write(tmp_path, gt, [obj(2, 5, box(0, 2))])
    assert main(args) == 2 and "frame 2 is beyond" in capsys.readouterr().err
    # Missing results file: an error, or empty results with --allow-missing.
    (tmp_path / "res" / "s.txt").unlink()
    assert main(args) == 2 and "not found" in capsys.readouterr().err
    assert main(args + ["--json", "--allow-missing"]) == 0
    assert json.loads(capsys.readouterr().out)["car"]["FN"] == 2


def test_in_memory_overlap_raises():
    gt = [obj(0, 1001, box(0, 4))]
    with pytest.raises(MotsFormatError, match="overlap"):
        score(gt, [obj(0, 5, box(0, 4)), obj(0, 6, box(3, 6))], 1)


def test_cli_rejects_bad_workers_and_a_folder_as_output(tmp_path, capsys):
    # Regression: --workers 0 / -3 were accepted silently (run as 1 process), and --output naming
    # an existing folder crashed with a traceback after the scoring.
    gt = [obj(0, 1001, box(0, 4))]
    args = _write(tmp_path, gt, [obj(0, 5, box(0, 4))])
    for bad in ("0", "-3"):
        with pytest.raises(SystemExit) as exc:
            main(args + ["--workers", bad])
        assert exc.value.code == 2
        assert "--workers" in capsys.readouterr().err
    out_dir = tmp_path / "report_dir"
    out_dir.mkdir()
    assert main(args + ["--output", str(out_dir)]) == 2
    err = capsys.readouterr().err
    assert str(out_dir) in err and "is a folder" in err
    assert list(out_dir.iterdir()) == [] and not list(tmp_path.glob(".report_dir.*"))


def test_cli_names_a_file_given_as_the_results_folder(tmp_path, capsys):
    # Regression: a results *file* passed as --results was reported as "results folder not found".
    gt = [obj(0, 1001, box(0, 4))]
    args = _write(tmp_path, gt, [obj(0, 5, box(0, 4))])
    results_file = str(tmp_path / "res" / "s.txt")
    args[args.index("--results") + 1] = results_file
    assert main(args) == 2
    err = capsys.readouterr().err
    assert results_file in err and "is a file; expected the results folder" in err
    args[args.index("--results") + 1] = str(tmp_path / "nowhere")
    assert main(args) == 2 and "results folder not found" in capsys.readouterr().err
