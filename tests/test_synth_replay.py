"""The replay dataset on real KITTI MOTS annotations: structure kept, masks rescaled, deterministic."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from segtrack.data import MotsObject, SeqmapEntry, encode_mask, read_mots_txt, read_seqmap, write_seqmap
from segtrack.synth import render_replay, write_preview
from segtrack.synth.replay import rescale_frame

SCALE = 0.5
# 0012 (train) from its start, and a sub-range of 0014 (val) that does not start at frame 0.
RANGES = [SeqmapEntry("0012", 0, 29), SeqmapEntry("0014", 50, 64)]


@pytest.fixture(scope="module")
def replay(kitti_mots_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("replay")
    write_seqmap(tmp / "mine.seqmap", RANGES)
    return render_replay(kitti_mots_dir, tmp / "mine.seqmap", tmp / "ds", scale=SCALE, seed=1), kitti_mots_dir


def test_structure_equals_source(replay: tuple[Path, Path]) -> None:
    root, src_root = replay
    for e in RANGES:
        src = read_mots_txt(src_root / "instances_txt" / f"{e.name}.txt", validate=False)
        out = read_mots_txt(root / "instances_txt" / f"{e.name}.txt", validate=True)  # disjoint, sizes, RLE
        H, W = src.image_size
        assert out.image_size == (round(H * SCALE), round(W * SCALE))
        frames = sorted((root / "image_02" / e.name).glob("*.png"))
        assert [int(p.stem) for p in frames] == list(range(e.first_frame, e.last_frame + 1))
        assert cv2.imread(str(frames[0])).shape == (*out.image_size, 3)
        want = {f: {(o.obj_id, o.class_id) for o in objs} for f, objs in src.frames.items() if e.first_frame <= f <= e.last_frame}
        got = {f: {(o.obj_id, o.class_id) for o in objs} for f, objs in out.frames.items()}
        assert got == want
        assert out.track_ids() == {i for ids in want.values() for i, _ in ids}


def test_areas_scale_with_scale_squared(replay: tuple[Path, Path]) -> None:
    root, src_root = replay
    ratios, total_src, total_out = [], 0, 0
    for e in RANGES:
        src = read_mots_txt(src_root / "instances_txt" / f"{e.name}.txt", validate=False)
        out = read_mots_txt(root / "instances_txt" / f"{e.name}.txt", validate=False)
        for f, objs in out.frames.items():
            src_area = {o.obj_id: o.area() for o in src.frames[f]}
            for o in objs:
                assert o.area() >= 1  # nothing vanishes
                total_src += src_area[o.obj_id]
                total_out += o.area()
                if src_area[o.obj_id] >= 2000:
                    ratios.append(o.area() / (SCALE**2 * src_area[o.obj_id]))
    assert len(ratios) > 50
    assert 0.95 < min(ratios) and max(ratios) < 1.05
    assert abs(total_out / (SCALE**2 * total_src) - 1) < 0.01


def test_seqmaps_metadata_and_preview(replay: tuple[Path, Path], tmp_path: Path) -> None:
    root, _ = replay
    as_tuples = lambda split: [(e.name, e.first_frame, e.last_frame) for e in read_seqmap(root / "seqmaps" / f"{split}.seqmap")]
    assert as_tuples("fulltrain") == as_tuples("mine") == [("0012", 0, 29), ("0014", 50, 64)]
    assert as_tuples("train") == [("0012", 0, 29)]  # the official split of each source sequence
    assert as_tuples("val") == [("0014", 50, 64)]
    meta = json.loads((root / "synth.json").read_text())
    assert meta["kind"] == "replay" and meta["scale"] == SCALE and meta["seed"] == 1
    png = write_preview(root, tmp_path / "p.png", sequence="0014", frames=4)
    sheet = cv2.imread(str(png))
    assert sheet.shape[1] == 2 * (612 + 4) + 4  # 612-px frames, two per row
    # The sheet is not a blank: tinted masks and the background differ strongly.
    assert sheet.std() > 20


def test_window_dataset_loads(replay: tuple[Path, Path]) -> None:
    from segtrack.data.window_dataset import MotsWindowDataset

    root, _ = replay
    ds = MotsWindowDataset(root, root / "seqmaps" / "val.seqmap", window=5, stride=5)
    assert len(ds) == 3
    images, targets, info = ds[0]
    assert info == {"sequence": "0014", "frames": [50, 51, 52, 53, 54]}
    assert tuple(images.shape) == (5, 3, 185, 612)
    assert int(targets[0]["ignore_mask"].sum()) > 0


def test_deterministic_bytes(kitti_mots_dir: Path, tmp_path: Path) -> None:
    write_seqmap(tmp_path / "s.seqmap", [SeqmapEntry("0012", 10, 13)])
    runs = [render_replay(kitti_mots_dir, tmp_path / "s.seqmap", tmp_path / f"o{i}", scale=0.25, seed=s) for i, s in enumerate((4, 4, 5))]
    files = [{str(p.relative_to(r)): p.read_bytes() for p in sorted(r.rglob("*")) if p.is_file()} for r in runs]
    assert files[0] == files[1]
    assert files[0]["instances_txt/0012.txt"] == files[2]["instances_txt/0012.txt"]  # annotations do not depend on the seed
    assert files[0]["image_02/0012/000010.png"] != files[2]["image_02/0012/000010.png"]


def test_vanishing_objects_keep_one_pixel() -> None:
    # Two 1-px-thin slivers in the same 4x4 output cell, and a big box, at scale 1/4.
    H, W = 40, 40
    thin_a = np.zeros((H, W), np.uint8)
    thin_a[9, 4:8] = 1  # output rows sample source rows 2, 6, 10, ...: rows 8 and 9 vanish
    thin_b = np.zeros((H, W), np.uint8)
    thin_b[8, 4:8] = 1
    big = np.zeros((H, W), np.uint8)
    big[20:40, 20:40] = 1
    objs = [MotsObject(0, 1000 + i, 1, H, W, encode_mask(m)) for i, m in enumerate((thin_a, thin_b, big), start=1)]
    idmap, rescued = rescale_frame(objs, 10, 10, [1, 2, 3])
    assert rescued == 2
    assert [(idmap == k).sum() for k in (1, 2, 3)] == [1, 1, 25]
    assert idmap[2, 1] == 1  # the cell both slivers cover: the first gets it,
    assert idmap[1, 1] == 2 or idmap[2, 0] == 2 or idmap[2, 2] == 2 or idmap[3, 1] == 2  # the second a neighbour


def test_bad_inputs(kitti_mots_dir: Path, tmp_path: Path) -> None:
    write_seqmap(tmp_path / "bad.seqmap", [SeqmapEntry("9999", 0, 3)])
    with pytest.raises(FileNotFoundError, match="9999"):
        render_replay(kitti_mots_dir, tmp_path / "bad.seqmap", tmp_path / "o")
    with pytest.raises(ValueError, match="scale"):
        render_replay(kitti_mots_dir, tmp_path / "bad.seqmap", tmp_path / "o", scale=0)
    assert not (tmp_path / "o").exists()
