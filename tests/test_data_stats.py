"""``segtrack stats``: counts and pixel totals, checked against independent computations."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from segtrack.cli import main
from segtrack.data import CAR, IGNORE, PEDESTRIAN, MotsObject, SeqmapEntry, encode_mask, read_mots_txt, write_mots_txt, write_seqmap
from segtrack.data.coco_rle import decode_rles

H, W = 10, 12


def _obj(frame: int, obj_id: int, class_id: int, mask: np.ndarray) -> MotsObject:
    return MotsObject(frame, obj_id, class_id, H, W, encode_mask(mask))


def _run_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:
    assert main(["stats", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_stats_tiny_known_numbers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    car = np.zeros((H, W), np.uint8)
    car[0:2, 0:3] = 1  # 6 px, box 6
    ped = np.zeros((H, W), np.uint8)
    ped[5, 5] = ped[6, 5] = ped[6, 6] = 1  # L shape: 3 px, box 2x2 = 4
    ign = np.zeros((H, W), np.uint8)
    ign[9, 0:10] = 1  # 10 px, box 10
    objects = [_obj(0, 1001, CAR, car), _obj(0, 2001, PEDESTRIAN, ped), _obj(0, 10000, IGNORE, ign)]
    objects += [_obj(3, 1001, CAR, car), _obj(3, 1002, CAR, ped)]
    write_mots_txt(tmp_path / "0007.txt", objects)
    stats = _run_json(capsys, "--annotations", str(tmp_path))
    s = stats["sequences"]["0007"]
    assert s["frames"] == 4  # no seqmap, no images: last annotated frame + 1
    assert s["car"] == {"masks": 3, "tracks": 2, "mask_pixels": 15, "box_pixels": 16, "ratio": 15 / 16}
    assert s["pedestrian"] == {"masks": 1, "tracks": 1, "mask_pixels": 3, "box_pixels": 4, "ratio": 0.75}
    assert s["total"] == {"masks": 5, "tracks": 4, "mask_pixels": 28, "box_pixels": 30, "ratio": 28 / 30}
    assert stats["all"] == {"frames": 4, **{k: s[k] for k in ("car", "pedestrian", "total")}}
    # A seqmap sets the frame count (and the sequences).
    write_seqmap(tmp_path / "s.seqmap", [SeqmapEntry("0007", 0, 9)])
    assert _run_json(capsys, "--annotations", str(tmp_path), "--seqmap", str(tmp_path / "s.seqmap"))["all"]["frames"] == 10


def test_stats_ratio_null_without_objects_and_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    car = np.zeros((H, W), np.uint8)
    car[1:3, 1:3] = 1
    write_mots_txt(tmp_path / "0001.txt", [_obj(0, 1001, CAR, car)])
    stats = _run_json(capsys, "--annotations", str(tmp_path))
    assert stats["all"]["pedestrian"] == {"masks": 0, "tracks": 0, "mask_pixels": 0, "box_pixels": 0, "ratio": None}
    assert main(["stats", "--annotations", str(tmp_path)]) == 0
    table = capsys.readouterr().out.splitlines()
    assert "car" in table[0] and "pedestrian" in table[0] and "total" in table[0]
    assert table[-1].split()[:2] == ["all", "1"] and "1.000" in table[-1]


def test_stats_bad_input_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "0000.txt").write_text("0 1001 1 10 12\n")
    assert main(["stats", "--annotations", str(tmp_path)]) == 2
    assert f"{tmp_path / '0000.txt'}:1: expected 6 space-separated columns" in capsys.readouterr().err


def test_stats_real_sequence(kitti_mots_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_seqmap(tmp_path / "one.seqmap", [SeqmapEntry("0014", 0, 105)])
    stats = _run_json(capsys, "--annotations", str(kitti_mots_dir), "--seqmap", str(tmp_path / "one.seqmap"))
    assert list(stats["sequences"]) == ["0014"]
    s = stats["sequences"]["0014"]
    assert s["frames"] == 106
    # Independent recount: decode every mask and measure it with NumPy.
    seq = read_mots_txt(kitti_mots_dir / "instances_txt" / "0014.txt")
    for key, class_id in (("car", CAR), ("pedestrian", PEDESTRIAN), ("total", None)):
        objs = [o for o in seq.objects() if class_id is None or o.class_id == class_id]
        mask_px = box_px = 0
        for o in objs:
            mask = decode_rles([o.rle_dict])[:, :, 0].astype(bool)
            rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
            mask_px += int(mask.sum())
            box_px += int((rows[-1] - rows[0] + 1) * (cols[-1] - cols[0] + 1))
        assert s[key]["masks"] == len(objs)
        assert s[key]["tracks"] == len({o.obj_id for o in objs})
        assert (s[key]["mask_pixels"], s[key]["box_pixels"]) == (mask_px, box_px)
        assert s[key]["ratio"] == pytest.approx(mask_px / box_px)
    assert (s["car"]["masks"], s["car"]["tracks"], s["pedestrian"]["masks"], s["pedestrian"]["tracks"]) == (459, 14, 121, 2)


@pytest.mark.parametrize(
    "split, frames, car, ped",
    [("train", 5027, (18831, 431), (8068, 99)), ("val", 2981, (8029, 151), (3347, 68))],
)
def test_stats_readme_facts(
    kitti_mots_dir: Path, capsys: pytest.CaptureFixture[str], split: str, frames: int, car: tuple, ped: tuple
) -> None:
    stats = _run_json(
        capsys, "--annotations", str(kitti_mots_dir / "instances_txt"), "--seqmap", str(kitti_mots_dir / "seqmaps" / f"{split}.seqmap")
    )
    overall = stats["all"]
    assert overall["frames"] == frames
    assert (overall["car"]["masks"], overall["car"]["tracks"]) == car
    assert (overall["pedestrian"]["masks"], overall["pedestrian"]["tracks"]) == ped
    assert overall["total"]["mask_pixels"] <= overall["total"]["box_pixels"]


def test_stats_motschallenge_seqmap_uses_file_numbering_like_eval(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # Regression: with --frame-base 1 the seqmap range was taken as 0-based, so a MOTSChallenge
    # seqmap '1..3' rejected frame 1 ("outside the sequence's frames 2..4") while `segtrack eval`
    # accepted the same files.
    car = np.zeros((H, W), np.uint8)
    car[0:2, 0:3] = 1
    write_mots_txt(tmp_path / "0005.txt", [_obj(0, 1001, CAR, car), _obj(2, 1001, CAR, car)], frame_base=1)
    assert (tmp_path / "0005.txt").read_text().split("\n")[0].startswith("1 1001 ")
    write_seqmap(tmp_path / "s.seqmap", [SeqmapEntry("0005", 1, 3)])
    argv = ["--annotations", str(tmp_path), "--seqmap", str(tmp_path / "s.seqmap"), "--frame-base", "1"]
    stats = _run_json(capsys, *argv)
    assert stats["all"]["frames"] == 3 and stats["all"]["car"]["masks"] == 2
    # Without a seqmap: frames up to the last annotated one (file frame 3 -> 3 frames).
    assert _run_json(capsys, "--annotations", str(tmp_path), "--frame-base", "1")["all"]["frames"] == 3
    # The evaluator reads the same seqmap the same way.
    assert main(["eval", "--gt", str(tmp_path), "--results", str(tmp_path), "--seqmap", str(tmp_path / "s.seqmap"),
                 "--frame-base", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["car"]["TP"] == 2
    # An annotation beyond the seqmap's last frame is named in file numbering.
    write_seqmap(tmp_path / "short.seqmap", [SeqmapEntry("0005", 1, 2)])
    assert main(["stats", "--annotations", str(tmp_path), "--seqmap", str(tmp_path / "short.seqmap"), "--frame-base", "1"]) == 2
    assert "frame 3 is outside the sequence's frames 1..2" in capsys.readouterr().err
    # A 1-based seqmap cannot start at frame 0.
    write_seqmap(tmp_path / "zero.seqmap", [SeqmapEntry("0005", 0, 2)])
    assert main(["stats", "--annotations", str(tmp_path), "--seqmap", str(tmp_path / "zero.seqmap"), "--frame-base", "1"]) == 2
    assert "starts at frame 0" in capsys.readouterr().err
