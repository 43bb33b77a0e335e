"""Input errors that name what is wrong, on copies of the real KITTI MOTS annotations: bytes that
are not UTF-8, a tracker YAML without a class, files numbered from 1 read from 0, and export
sizes the network cannot detect at."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from segtrack.cli import main
from segtrack.data import MotsDatasetIndex, MotsFormatError, read_mots_txt, read_seqmap
from segtrack.tracking import TrackerConfig, TrackerConfigError

SEQ = "0014"  # 106 frames, frames 0..105 annotated


def copy_gt(kitti: Path, folder: Path, shift: int = 0) -> Path:
    """``folder/<SEQ>.txt``: the real annotations, every frame number plus ``shift``."""
    folder.mkdir(parents=True, exist_ok=True)
    src = kitti / "instances_txt" / f"{SEQ}.txt"
    out = folder / f"{SEQ}.txt"
    if shift == 0:
        shutil.copy(src, out)
    else:
        lines = []
        for line in src.read_text().splitlines():
            frame, rest = line.split(" ", 1)
            lines.append(f"{int(frame) + shift} {rest}")
        out.write_text("\n".join(lines) + "\n")
    return out


def put_byte(path: Path, line: int, column: int, byte: int = 0xE9) -> int:
    """Replace the byte at ``line``/``column`` (1-based) by ``byte``; returns its file offset."""
    data = bytearray(path.read_bytes())
    offset = 0
    for _ in range(line - 1):
        offset = data.index(b"\n", offset) + 1
    offset += column - 1
    data[offset] = byte
    path.write_bytes(bytes(data))
    return offset


def seqmap(path: Path, first: int, last: int) -> Path:
    path.write_text(f"{SEQ} empty {first:06d} {last:06d}\n")
    return path


# --------------------------------------------------------------------------- not UTF-8


def test_annotation_not_utf8_names_file_line_offset(kitti_mots_dir: Path, tmp_path: Path, capsys) -> None:
    txt = copy_gt(kitti_mots_dir, tmp_path / "ann")
    offset = put_byte(txt, line=61, column=30)  # inside the RLE string
    with pytest.raises(MotsFormatError) as info:
        read_mots_txt(txt)
    assert str(info.value) == (f"{txt}:61: byte 0xe9 at byte offset {offset} (column 30) is not UTF-8; expected ASCII "
                               "text (time_frame object_id class_id img_height img_width rle per line)")
    assert main(["stats", "--annotations", str(tmp_path / "ann")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{txt}:61: byte 0xe9 at byte offset {offset}" in err


def test_results_not_utf8_in_eval(kitti_mots_dir: Path, tmp_path: Path, capsys) -> None:
    copy_gt(kitti_mots_dir, tmp_path / "gt")
    res = copy_gt(kitti_mots_dir, tmp_path / "res")
    offset = put_byte(res, line=200, column=1, byte=0xFF)
    rc = main(["eval", "--gt", str(tmp_path / "gt"), "--results", str(tmp_path / "res"),
               "--seqmap", str(seqmap(tmp_path / "s.seqmap", 0, 105))])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert f"{res}:200: byte 0xff at byte offset {offset} (column 1) is not UTF-8; expected ASCII text" in err


def test_seqmap_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "s.seqmap"
    path.write_bytes(b"0002 empty 000000 000232\n0014 empty 00000\xe9 000105\n")
    with pytest.raises(MotsFormatError) as info:
        read_seqmap(path)
    assert str(info.value) == (f"{path}:2: byte 0xe9 at byte offset {25 + 16} (column 17) is not UTF-8; expected ASCII text "
                               "('<seq> empty <first_frame> <last_frame>' per line)")


def test_tracker_yaml_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "t.yaml"
    path.write_bytes(b"classes:\n  car: {keep_alive: 4}  # \xe9t\xe9\n")
    with pytest.raises(TrackerConfigError) as info:
        TrackerConfig.from_yaml(path)
    assert str(info.value) == f"{path}: <yaml>: line 2: byte 0xe9 at byte offset {9 + 26} (column 27) is not UTF-8; expected a UTF-8 YAML file"
    path.write_text("classes:\n  car: {keep_alive: 4}  # été\n  pedestrian: {}\n", encoding="utf-8")
    assert TrackerConfig.from_yaml(path).classes[1].keep_alive == 4  # UTF-8 comments are fine


# --------------------------------------------------------------------------- a class left out


def test_tracker_yaml_without_a_class_keeps_its_defaults_and_says_so(tmp_path: Path, capsys) -> None:
    path = tmp_path / "cars.yaml"
    path.write_text("classes:\n  car: {score_threshold: 0.7}\n")
    cfg = TrackerConfig.from_yaml(path)
    err = capsys.readouterr().err
    assert cfg.classes[1].score_threshold == 0.7
    assert cfg.classes[2] == TrackerConfig().classes[2]  # pedestrians are still tracked, with the defaults
    assert err.count("\n") == 1 and err.startswith(f"warning: {path}: classes has no pedestrian section; pedestrian is tracked")
    path.write_text("classes:\n  car: {score_threshold: 0.7}\n  pedestrian: {}\n")
    assert TrackerConfig.from_yaml(path) == cfg and capsys.readouterr().err == ""
    path.write_text("matching: cascade\n")  # no classes section at all: every default, nothing to say
    assert TrackerConfig.from_yaml(path).classes == TrackerConfig().classes and capsys.readouterr().err == ""


# --------------------------------------------------------------------------- 1-based files read from 0


def eval_car(tmp_path: Path, results: str, seqmap_path: Path) -> tuple[int, dict | None]:
    """``segtrack eval`` of ``tmp_path/gt1`` against ``tmp_path/<results>``: exit status, report."""
    out = tmp_path / f"report-{len(list(tmp_path.glob('report-*')))}.json"
    rc = main(["eval", "--gt", str(tmp_path / "gt1"), "--results", str(tmp_path / results), "--seqmap",
               str(seqmap_path), "--classes", "car", "--output", str(out)])
    return rc, json.loads(out.read_text()) if out.is_file() else None


def test_one_based_gt_read_from_zero_is_named(kitti_mots_dir: Path, tmp_path: Path, capsys) -> None:
    gt1 = copy_gt(kitti_mots_dir, tmp_path / "gt1", shift=1)  # MOTSChallenge numbering: 1..106
    copy_gt(kitti_mots_dir, tmp_path / "res0")  # results numbered from 0 (segtrack track's)
    # The seqmap fits the 1-based file: scored one frame apart, so the score is badly off.
    rc, report = eval_car(tmp_path, "res0", seqmap(tmp_path / "one.seqmap", 1, 106))
    err = capsys.readouterr().err
    assert rc == 0 and report["car"]["sMOTSA"] == pytest.approx(16.20, abs=0.01)
    hint = [line for line in err.splitlines() if str(gt1) in line]
    assert len(hint) == 1 and hint[0].startswith(f"warning: {gt1}: ground truth frames run 1..106: no frame 0")
    assert "pass --frame-base 1" in hint[0]

    # A KITTI seqmap (0..105): the 1-based file cannot fit; the error says why.
    rc, _ = eval_car(tmp_path, "res0", seqmap(tmp_path / "zero.seqmap", 0, 105))
    err = capsys.readouterr().err
    first_line_of_106 = next(i for i, line in enumerate(gt1.read_text().splitlines(), 1) if line.startswith("106 "))
    assert rc == 2 and err.count("\n") == 1
    assert (f"{gt1}:{first_line_of_106}: ground truth: frame 106 is beyond the sequence's last frame 105 (0..105) "
            "and there is no frame 0: numbered from 1 (MOTSChallenge)? pass --frame-base 1") in err


def test_one_based_results_against_zero_based_gt(kitti_mots_dir: Path, tmp_path: Path, capsys) -> None:
    copy_gt(kitti_mots_dir, tmp_path / "gt1")  # the real, 0-based ground truth
    res1 = copy_gt(kitti_mots_dir, tmp_path / "res1", shift=1)
    rc, _ = eval_car(tmp_path, "res1", seqmap(tmp_path / "zero.seqmap", 0, 105))
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert f"{res1}:" in err and "results: frame 106 is beyond" in err and "pass --frame-base 1" in err


def test_real_zero_based_files_get_no_hint(kitti_mots_dir: Path, tmp_path: Path, capsys) -> None:
    copy_gt(kitti_mots_dir, tmp_path / "gt1")  # the real, 0-based file under the same name
    copy_gt(kitti_mots_dir, tmp_path / "res0")
    rc, report = eval_car(tmp_path, "res0", seqmap(tmp_path / "zero.seqmap", 0, 105))
    assert rc == 0 and report["car"]["sMOTSA"] == 100.0
    assert "frame-base" not in capsys.readouterr().err
    index = MotsDatasetIndex(kitti_mots_dir, kitti_mots_dir / "seqmaps" / "val.seqmap")
    for name in index.sequences:
        index.annotations(name)
    assert "frame-base" not in capsys.readouterr().err


def test_one_based_annotations_in_the_dataset_index(kitti_mots_dir: Path, tmp_path: Path, capsys) -> None:
    gt1 = copy_gt(kitti_mots_dir, tmp_path / "ann", shift=1)
    # No seqmap, no images: the length comes from the file, which would count one frame too many.
    index = MotsDatasetIndex(tmp_path / "ann")
    assert index.num_frames(SEQ) == 107
    err = capsys.readouterr().err
    assert err.startswith(f"warning: {gt1}: annotations frames run 1..106") and "--frame-base 1" in err
    # A 0-based seqmap: an error naming the line of the first object of the last frame.
    first_line_of_106 = next(i for i, line in enumerate(gt1.read_text().splitlines(), 1) if line.startswith("106 "))
    index = MotsDatasetIndex(tmp_path / "ann", seqmap(tmp_path / "zero.seqmap", 0, 105))
    with pytest.raises(MotsFormatError) as info:
        index.annotations(SEQ)
    assert str(info.value).startswith(f"{gt1}:{first_line_of_106}: annotations: frame 106 is beyond the sequence's "
                                      "last frame 105 (0..105) and there is no frame 0")
    # Read as what it is, it is the real sequence and nothing is said.
    index = MotsDatasetIndex(tmp_path / "ann", seqmap(tmp_path / "one.seqmap", 1, 106), frame_base=1)
    assert len(index.annotations(SEQ)) == len(read_mots_txt(kitti_mots_dir / "instances_txt" / f"{SEQ}.txt"))
    assert capsys.readouterr().err == ""


# --------------------------------------------------------------------------- export sizes


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from test_export_module import save_checkpoint, tiny_config

    return save_checkpoint(tmp_path_factory.mktemp("export_size") / "last.ckpt", tiny_config())


@pytest.mark.parametrize("height, width", [(7, 7), (1, 1), (15, 64), (64, 15)])
def test_export_refuses_sizes_the_network_cannot_detect_at(tiny_ckpt: Path, tmp_path: Path, capsys, height, width) -> None:
    out = tmp_path / "m.pt"
    rc = main(["export", "--checkpoint", str(tiny_ckpt), "--out", str(out), "--height", str(height), "--width", str(width)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and not out.exists()
    # The tiny network: C4 features at stride 16, smallest anchor 8 px.
    assert f"--height/--width {height}x{width}: this network needs at least 16x16" in err


def test_minimum_follows_the_network() -> None:
    from segtrack.deploy.export import minimum_input_side
    from segtrack.models import ModelConfig, build_model

    from test_export_module import tiny_config

    assert minimum_input_side(build_model(tiny_config())) == 16  # C4 stride 16 > anchor 8
    assert minimum_input_side(build_model(tiny_config(layout="fpn"))) == 32  # RoI levels down to stride 32
    assert minimum_input_side(build_model(tiny_config(anchor_sizes=[40, 64, 128, 256, 512]))) == 40  # the 40x40 anchor
    assert minimum_input_side(build_model(ModelConfig(backbone_depth=18, base_width=8))) == 32  # anchor 32


def test_export_verification_fails_where_the_network_cannot_detect(tiny_ckpt: Path, tmp_path: Path) -> None:
    from segtrack.deploy.export import ExportError, ExportOptions, export_network
    from segtrack.models import build_model

    from test_export_module import tiny_config

    # An any-size export whose resize rule shrinks the 96x320 test frames to 8x27.
    cfg = tiny_config(min_size=8, max_size=27)
    with pytest.raises(ExportError, match=r"cannot detect at the 8x27 test size \(needs 16x16"):
        export_network(build_model(cfg).eval(), cfg, tmp_path / "m.pt", ExportOptions(window=2))
    assert not (tmp_path / "m.pt").exists()
