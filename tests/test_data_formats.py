"""Text and PNG formats, validation errors, and the facts of the real KITTI MOTS annotations."""

from __future__ import annotations

import os
import random
import threading
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pytest

from segtrack.data import (
    CAR,
    IGNORE,
    PEDESTRIAN,
    DatasetLayoutError,
    MotsDatasetIndex,
    MotsFormatError,
    MotsObject,
    MotsSequence,
    SeqmapEntry,
    encode_mask,
    read_instance_png,
    read_mots_txt,
    read_png_sequence,
    read_seqmap,
    write_instance_png,
    write_mots_txt,
    write_png_sequence,
    write_seqmap,
)
from segtrack.data.coco_rle import rle_areas
from segtrack.data.rle_counts import rle_counts_total, rle_counts_totals

# ---------------------------------------------------------------------------------------------
# Real annotations (parsed and validated once per session)


@pytest.fixture(scope="session")
def real_sequences(kitti_mots_dir: Path) -> dict[str, MotsSequence]:
    # read_mots_txt validates by default: this fixture is the "every real file validates" check.
    paths = sorted((kitti_mots_dir / "instances_txt").glob("*.txt"))
    return {p.stem: read_mots_txt(p) for p in paths}


def test_all_21_real_files_validate(real_sequences: dict[str, MotsSequence]) -> None:
    assert sorted(real_sequences) == [f"{i:04d}" for i in range(21)]
    assert sum(len(s) for s in real_sequences.values()) > 40_000


@pytest.mark.parametrize(
    "split, frames, car_masks, ped_masks, car_tracks, ped_tracks",
    [("train", 5027, 18831, 8068, 431, 99), ("val", 2981, 8029, 3347, 151, 68)],
)
def test_readme_facts(
    kitti_mots_dir: Path,
    real_sequences: dict[str, MotsSequence],
    split: str,
    frames: int,
    car_masks: int,
    ped_masks: int,
    car_tracks: int,
    ped_tracks: int,
) -> None:
    entries = read_seqmap(kitti_mots_dir / "seqmaps" / f"{split}.seqmap")
    assert sum(e.num_frames for e in entries) == frames
    classes: Counter[int] = Counter()
    tracks: Counter[int] = Counter()
    for e in entries:
        seq = real_sequences[e.name]
        classes.update(o.class_id for o in seq.objects())
        tracks[CAR] += len(seq.track_ids(CAR))
        tracks[PEDESTRIAN] += len(seq.track_ids(PEDESTRIAN))
        # Every annotated frame lies inside the seqmap range.
        assert e.first_frame <= min(seq.frames) and max(seq.frames) <= e.last_frame
    assert (classes[CAR], classes[PEDESTRIAN]) == (car_masks, ped_masks)
    assert (tracks[CAR], tracks[PEDESTRIAN]) == (car_tracks, ped_tracks)


def test_ignore_lines(real_sequences: dict[str, MotsSequence]) -> None:
    per_frame = [
        sum(o.class_id == IGNORE for o in objs) for seq in real_sequences.values() for objs in seq.frames.values()
    ]
    assert sum(per_frame) == 7743
    assert max(per_frame) == 1  # never two ignore lines in one frame
    assert all(o.obj_id == 10000 for s in real_sequences.values() for o in s.objects() if o.class_id == IGNORE)


def test_real_round_trip_identical(kitti_mots_dir: Path, real_sequences: dict[str, MotsSequence], tmp_path: Path) -> None:
    for name, seq in real_sequences.items():
        out = tmp_path / f"{name}.txt"
        write_mots_txt(out, seq)
        assert out.read_bytes() == (kitti_mots_dir / "instances_txt" / f"{name}.txt").read_bytes(), name
    # MOTSChallenge numbering: frames move by one on disk and come back unchanged.
    seq = real_sequences["0002"]
    write_mots_txt(tmp_path / "mc.txt", seq, frame_base=1)
    first = (tmp_path / "mc.txt").read_text().split("\n", 1)[0].split()
    assert int(first[0]) == min(seq.frames) + 1
    back = read_mots_txt(tmp_path / "mc.txt", frame_base=1)
    assert back.frames == seq.frames


def test_vectorised_rle_totals_match_reference(real_sequences: dict[str, MotsSequence]) -> None:
    objs = [o for s in real_sequences.values() for o in s.objects()]
    sample = random.Random(0).sample(objs, 300)
    totals, ok = rle_counts_totals([o.rle for o in sample])
    assert ok.all()
    assert totals.tolist() == [rle_counts_total(o.rle) for o in sample] == [o.height * o.width for o in sample]
    rng = random.Random(1)
    for _ in range(200):
        strings = ["".join(chr(rng.randint(44, 115)) for _ in range(rng.randint(0, 14))) for _ in range(rng.randint(1, 12))]
        strings.insert(rng.randint(0, len(strings)), sample[rng.randrange(len(sample))].rle)
        totals, ok = rle_counts_totals(strings)
        for s, total, fast in zip(strings, totals.tolist(), ok.tolist()):
            if fast:  # where the fast path answers, it must agree with the reference
                assert total == rle_counts_total(s), s


def test_rle_areas_beyond_pycocotools_chunk() -> None:
    mask = np.zeros((5, 6), np.uint8)
    mask[1:3, 2:5] = 1
    rle = {"size": [5, 6], "counts": encode_mask(mask).encode()}
    assert rle_areas([rle] * 600).tolist() == [6] * 600


# ---------------------------------------------------------------------------------------------
# Bad inputs: each names the file and the offending line

H, W = 6, 8


def _mask(y0: int, y1: int, x0: int, x1: int, h: int = H, w: int = W) -> str:
    m = np.zeros((h, w), np.uint8)
    m[y0:y1, x0:x1] = 1
    return encode_mask(m)


def _good_lines() -> list[str]:
    return [
        f"0 1001 1 {H} {W} {_mask(0, 2, 0, 3)}",
        f"0 2001 2 {H} {W} {_mask(3, 5, 0, 2)}",
        f"0 10000 10 {H} {W} {_mask(5, 6, 6, 8)}",
        f"1 1001 1 {H} {W} {_mask(0, 2, 1, 4)}",
    ]


def _write(tmp_path: Path, lines: list[str]) -> Path:
    path = tmp_path / "0000.txt"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_good_file_reads(tmp_path: Path) -> None:
    seq = read_mots_txt(_write(tmp_path, _good_lines()))
    assert sorted(seq.frames) == [0, 1]
    assert [o.obj_id for o in seq.frames[0]] == [1001, 2001, 10000]
    assert seq.frames[1][0].decode()[0:2, 1:4].all()


BAD_CASES = [
    # (line index to replace, replacement, expected line, message fragment)
    (1, f"0 2001 2 {H} {W}", 2, "expected 6 space-separated columns"),
    (1, f"0 2001 2 {H} {W} {_mask(3, 5, 0, 2)} extra", 2, "got 7"),
    (1, f"0 2001.5 2 {H} {W} {_mask(3, 5, 0, 2)}", 2, "object_id must be an integer"),
    (3, f"x 1001 1 {H} {W} {_mask(0, 2, 1, 4)}", 4, "time_frame must be an integer"),
    (1, f"0 2001 3 {H} {W} {_mask(3, 5, 0, 2)}", 2, "unknown class_id 3"),
    (1, f"0 2001 2 {H} {W} {_mask(3, 5, 0, 2, h=H, w=W + 1)}", 2, "RLE covers 54 pixels"),
    (1, f"0 2001 2 {H} {W} ab\x7f", 2, "invalid character"),
    (1, f"0 2001 2 {H} {W} 0o", 2, "ends inside a run"),
    (1, f"0 1001 2 {H} {W} {_mask(3, 5, 0, 2)}", 2, "object id 1001 appears twice (first at line 1)"),
    (1, f"0 2001 2 {H} {W} {_mask(1, 4, 0, 2)}", 2, "masks of objects 1001 and 2001 overlap"),
    (2, f"0 10000 10 {H} {W} {_mask(4, 6, 0, 8)}", 3, "masks of objects 2001 and 10000 overlap"),
    (3, f"1 1001 1 {H + 1} {W} {_mask(0, 2, 1, 4, h=H + 1)}", 4, "image size 7x8 differs from 6x8 (line 1)"),
    (3, f"-1 1001 1 {H} {W} {_mask(0, 2, 1, 4)}", 4, "below the first frame"),
]


@pytest.mark.parametrize("index, line, expected_line, fragment", BAD_CASES)
def test_bad_input_names_file_and_line(tmp_path: Path, index: int, line: str, expected_line: int, fragment: str) -> None:
    lines = _good_lines()
    lines[index] = line
    path = _write(tmp_path, lines)
    with pytest.raises(MotsFormatError) as err:
        read_mots_txt(path)
    assert str(err.value).startswith(f"{path}:{expected_line}: "), str(err.value)
    assert fragment in str(err.value)
    assert err.value.line == expected_line and err.value.path == str(path)


def test_frames_outside_seqmap_range(tmp_path: Path) -> None:
    path = _write(tmp_path, _good_lines())
    with pytest.raises(MotsFormatError, match=r"0000\.txt:4: frame 1 is outside the sequence's frames 0\.\.0"):
        read_mots_txt(path, frame_range=(0, 0))
    seqmap = tmp_path / "s.seqmap"
    write_seqmap(seqmap, [SeqmapEntry("0000", 1, 5)])
    index = MotsDatasetIndex(tmp_path, seqmap)
    with pytest.raises(MotsFormatError, match=r"0000\.txt:1: frame 0 is outside the sequence's frames 1\.\.5"):
        index.annotations("0000")


def test_motschallenge_frame_zero_is_an_error(tmp_path: Path) -> None:
    path = _write(tmp_path, _good_lines())  # frames 0 and 1 written 0-based
    with pytest.raises(MotsFormatError, match=r":1: time_frame 0 is below the first frame \(1\)"):
        read_mots_txt(path, frame_base=1)


def test_seqmap_sequence_without_annotations(tmp_path: Path) -> None:
    _write(tmp_path, _good_lines())
    write_seqmap(tmp_path / "s.seqmap", [SeqmapEntry("0000", 0, 1), SeqmapEntry("0042", 0, 3)])
    with pytest.raises(DatasetLayoutError, match="0042.txt: annotations of sequence 0042 not found"):
        MotsDatasetIndex(tmp_path, tmp_path / "s.seqmap")


def test_index_roots_and_frame_counts(tmp_path: Path) -> None:
    # A bare folder of <seq>.txt and a root holding instances_txt/ index the same way.
    bare = tmp_path / "bare"
    bare.mkdir()
    _write(bare, _good_lines())
    root = tmp_path / "root" / "instances_txt"
    root.mkdir(parents=True)
    _write(root, _good_lines())
    for r in (bare, root.parent):
        index = MotsDatasetIndex(r)
        assert index.sequences == ["0000"]
        assert index.num_frames("0000") == 2  # last annotated frame + 1
    # With images, the number of images counts (frames after the last annotation included).
    img_dir = root.parent / "image_02" / "0000"
    img_dir.mkdir(parents=True)
    for f in range(5):
        (img_dir / f"{f:06d}.png").write_bytes(b"")
    assert MotsDatasetIndex(root.parent).num_frames("0000") == 5
    assert MotsDatasetIndex(root.parent, [SeqmapEntry("0000", 0, 3)]).frame_range("0000") == (0, 3)


# ---------------------------------------------------------------------------------------------
# PNG instance maps


def test_png_round_trip(tmp_path: Path) -> None:
    objs = [
        MotsObject(3, 1002, CAR, H, W, _mask(0, 2, 0, 3)),
        MotsObject(3, 2005, PEDESTRIAN, H, W, _mask(3, 5, 0, 2)),
        MotsObject(3, 10000, IGNORE, H, W, _mask(5, 6, 6, 8)),
    ]
    path = tmp_path / "000003.png"
    write_instance_png(path, objs, H, W)
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.shape == (H, W)
    assert raw[0, 0] == 1002 and raw[5, 7] == 10000 and raw[2, 5] == 0
    back = read_instance_png(path)  # frame taken from the file name
    assert [(o.frame, o.obj_id, o.class_id, o.rle) for o in back] == [(o.frame, o.obj_id, o.class_id, o.rle) for o in objs]


def test_png_sequence_round_trip_real(real_sequences: dict[str, MotsSequence], tmp_path: Path) -> None:
    seq = real_sequences["0002"]
    first = MotsSequence.from_objects("0002", [o for o in seq.objects() if o.frame < 4])
    write_png_sequence(tmp_path / "0002", first)
    back = read_png_sequence(tmp_path / "0002")
    assert sorted(back.frames) == sorted(first.frames)
    for frame, objs in first.frames.items():
        key = lambda o: o.obj_id  # noqa: E731
        assert [(o.obj_id, o.class_id, o.rle) for o in sorted(objs, key=key)] == [
            (o.obj_id, o.class_id, o.rle) for o in back.frames[frame]
        ]


def test_png_bad_class_and_bad_ids(tmp_path: Path) -> None:
    array = np.zeros((H, W), np.uint16)
    array[0, 0] = 3001
    cv2.imwrite(str(tmp_path / "000000.png"), array)
    with pytest.raises(MotsFormatError, match=r"000000\.png: pixel value 3001 gives class 3"):
        read_instance_png(tmp_path / "000000.png")
    with pytest.raises(ValueError, match="id must be class_id \\* 1000"):
        write_instance_png(tmp_path / "x.png", [MotsObject(0, 7, CAR, H, W, _mask(0, 1, 0, 1))], H, W)
    overlapping = [MotsObject(0, 1001, CAR, H, W, _mask(0, 2, 0, 2)), MotsObject(0, 1002, CAR, H, W, _mask(1, 3, 1, 3))]
    with pytest.raises(ValueError, match="objects 1001 and 1002 overlap"):
        write_instance_png(tmp_path / "y.png", overlapping, H, W)
    assert not (tmp_path / "y.png").exists()


def test_index_reads_png_maps(tmp_path: Path) -> None:
    (tmp_path / "txt").mkdir()
    seq = read_mots_txt(_write(tmp_path / "txt", _good_lines()))
    write_png_sequence(tmp_path / "root" / "instances" / "0000", seq)
    index = MotsDatasetIndex(tmp_path / "root")
    assert index.sequences == ["0000"]
    got = index.annotations("0000")
    assert {(o.frame, o.obj_id, o.rle) for o in got.objects()} == {(o.frame, o.obj_id, o.rle) for o in seq.objects()}


def test_seqmap_from_a_pipe_and_a_folder(tmp_path: Path) -> None:
    # Regression: `--seqmap <(...)` (a FIFO) was "seqmap file not found", and so was a folder.
    fifo = tmp_path / "s.fifo"
    os.mkfifo(fifo)
    writer = threading.Thread(target=lambda: fifo.write_text("0002 empty 000000 000232\n"), daemon=True)
    writer.start()
    try:
        assert read_seqmap(fifo) == [SeqmapEntry("0002", 0, 232)]
    finally:
        writer.join(timeout=5)
    with pytest.raises(IsADirectoryError, match=r"is a folder; expected a seqmap file"):
        read_seqmap(tmp_path)
    with pytest.raises(FileNotFoundError, match=r"nope\.seqmap: seqmap file not found"):
        read_seqmap(tmp_path / "nope.seqmap")
