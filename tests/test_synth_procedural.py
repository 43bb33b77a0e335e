"""The procedural dataset: layout, validity, determinism, scene properties, CLI and preview."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from segtrack.cli import main
from segtrack.data import CAR, IGNORE, IGNORE_ID, PEDESTRIAN, read_mots_txt, read_seqmap
from segtrack.synth import generate_procedural, write_preview
from segtrack.synth.procedural import split_names

H, W, FRAMES, SEQS = 128, 256, 40, 4


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return generate_procedural(tmp_path_factory.mktemp("proc") / "ds", sequences=SEQS, frames=FRAMES, height=H, width=W, seed=3)


def _load(root: Path) -> dict[str, object]:
    return {p.stem: read_mots_txt(p, validate=True) for p in sorted((root / "instances_txt").glob("*.txt"))}


def _tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_layout_and_validation(dataset: Path) -> None:
    seqs = _load(dataset)
    assert sorted(seqs) == ["0000", "0001", "0002", "0003"]
    for name, seq in seqs.items():
        frames = sorted((dataset / "image_02" / name).glob("*.png"))
        assert [p.name for p in frames] == [f"{i:06d}.png" for i in range(FRAMES)]
        img = cv2.imread(str(frames[0]))
        assert img.shape == (H, W, 3)
        assert seq.image_size == (H, W)
        assert set(seq.frames) <= set(range(FRAMES))
    assert [e.name for e in read_seqmap(dataset / "seqmaps" / "train.seqmap")] == ["0000", "0001", "0002"]
    assert [(e.name, e.first_frame, e.last_frame) for e in read_seqmap(dataset / "seqmaps" / "val.seqmap")] == [("0003", 0, FRAMES - 1)]
    assert len(read_seqmap(dataset / "seqmaps" / "fulltrain.seqmap")) == SEQS
    meta = json.loads((dataset / "synth.json").read_text())
    assert meta["seed"] == 3 and meta["kind"] == "procedural" and meta["splits"]["val"] == ["0003"]
    assert "seed 3" in (dataset / "README.md").read_text().replace("--seed", "seed")


def test_split_rule() -> None:
    names = [f"{i:04d}" for i in range(9)]
    assert split_names(names) == (names[:7], names[7:])
    assert split_names(names[:3]) == (names[:2], names[2:3])
    assert split_names(names[:1]) == ([], names[:1])
    assert split_names(names, val_sequences=2) == (names[:7], names[7:])
    assert split_names(names, val_sequences=5) == (names[:4], names[4:])
    for bad in (0, 10):
        with pytest.raises(ValueError, match="val_sequences must be between 1 and sequences"):
            split_names(names, val_sequences=bad)


def test_val_sequences_split_keeps_each_sequence(tmp_path: Path) -> None:
    """A larger train split adds sequences; sequence i is the same either way (seeded per index)."""
    small = generate_procedural(tmp_path / "a", sequences=3, frames=2, height=64, width=96)
    large = generate_procedural(tmp_path / "b", sequences=5, frames=2, height=64, width=96, val_sequences=2)
    assert [e.name for e in read_seqmap(large / "seqmaps" / "train.seqmap")] == ["0000", "0001", "0002"]
    assert [e.name for e in read_seqmap(large / "seqmaps" / "val.seqmap")] == ["0003", "0004"]
    for name in ("0000", "0001", "0002"):
        assert (small / "instances_txt" / f"{name}.txt").read_bytes() == (large / "instances_txt" / f"{name}.txt").read_bytes()
    assert json.loads((large / "synth.json").read_text())["val_sequences"] == 2
    assert "--val-sequences 2" in (large / "README.md").read_text()
    with pytest.raises(ValueError, match="val_sequences"):
        generate_procedural(tmp_path / "c", sequences=2, frames=2, val_sequences=2.5)


def test_masks_disjoint_sizes_and_counts(dataset: Path) -> None:
    car_w, ped_h, ped_w, per_frame = [], [], [], []
    for seq in _load(dataset).values():
        for frame, objs in seq.frames.items():
            stack = np.stack([o.decode() for o in objs]).astype(np.int32)
            assert stack.sum(axis=0).max() <= 1, f"overlap in frame {frame}"
            real = [o for o in objs if o.class_id != IGNORE]
            per_frame.append(len(real))
            for o in real:
                assert o.area() >= 10  # tiny remnants are dropped from the annotation
                x, y, w, h = o.bbox_xywh()
                # Boxes away from the borders are unclipped (occlusion may still shrink them).
                if x > 0 and x + w < W:
                    (car_w if o.class_id == CAR else ped_w).append(w)
                    if o.class_id == PEDESTRIAN:
                        ped_h.append(h)
    assert max(per_frame) <= 6 and np.mean(per_frame) >= 2.0
    assert 18 <= np.percentile(car_w, 10) and max(car_w) <= 62 and np.median(car_w) >= 25
    assert max(ped_h) <= 51 and np.percentile(ped_h, 10) >= 20
    assert 8 <= np.median(ped_w) <= 20


def test_entries_exits_and_occlusion(dataset: Path) -> None:
    entries = exits = occluded = 0
    for seq in _load(dataset).values():
        tracks: dict[int, list] = {}
        for o in seq.objects():
            if o.class_id != IGNORE:
                tracks.setdefault(o.obj_id, []).append(o)
        for objs in tracks.values():
            first, last = objs[0], objs[-1]
            fx, _, fw, _ = first.bbox_xywh()
            lx, _, lw, _ = last.bbox_xywh()
            entries += first.frame > 0 and (fx == 0 or fx + fw >= W)
            exits += last.frame < FRAMES - 1 and (lx == 0 or lx + lw >= W)
        for objs in seq.frames.values():
            boxes = [o.bbox_xywh() for o in objs if o.class_id != IGNORE]
            for i, (x1, y1, w1, h1) in enumerate(boxes):
                for x2, y2, w2, h2 in boxes[i + 1:]:
                    iw = min(x1 + w1, x2 + w2) - max(x1, x2)
                    ih = min(y1 + h1, y2 + h2) - max(y1, y2)
                    occluded += iw > 3 and ih > 3  # disjoint masks, overlapping boxes: one hides the other
    assert entries >= 2 and exits >= 2
    assert occluded >= 10


def test_deterministic_bytes(tmp_path: Path) -> None:
    a = generate_procedural(tmp_path / "a", sequences=2, frames=8, seed=11)
    b = generate_procedural(tmp_path / "b", sequences=2, frames=8, seed=11)
    c = generate_procedural(tmp_path / "c", sequences=2, frames=8, seed=12)
    ta, tb, tc = _tree_bytes(a), _tree_bytes(b), _tree_bytes(c)
    assert ta == tb
    assert ta.keys() == tc.keys() and ta["image_02/0000/000000.png"] != tc["image_02/0000/000000.png"]


def test_ignore_region_and_crossing_twins(tmp_path: Path) -> None:
    root = generate_procedural(tmp_path / "d", sequences=2, frames=40, seed=5, ignore_prob=1.0, twin_prob=1.0)
    meta = json.loads((root / "synth.json").read_text())
    for name, seq in _load(root).items():
        ign = [o for o in seq.objects() if o.class_id == IGNORE]
        assert ign and all(o.obj_id == IGNORE_ID for o in ign)
        assert len(ign) >= FRAMES - 2  # one per frame unless objects cover the patch entirely
        (a, b), = meta["stats"][name]["crossing_twins"]
        centres = {}
        colours = {}
        for f, objs in seq.frames.items():
            by_id = {o.obj_id: o for o in objs}
            if a in by_id and b in by_id:
                xa = by_id[a].bbox_xywh()[0] + by_id[a].bbox_xywh()[2] / 2
                xb = by_id[b].bbox_xywh()[0] + by_id[b].bbox_xywh()[2] / 2
                centres[f] = xa - xb
        # They cross: the sign of their horizontal offset flips while both are visible.
        signs = {np.sign(v) for v in centres.values() if abs(v) > 2}
        assert signs == {-1.0, 1.0}, centres
        # And they look alike: mean colours much closer than a typical other track's.
        img_of = lambda f: cv2.cvtColor(cv2.imread(str(root / "image_02" / name / f"{f:06d}.png")), cv2.COLOR_BGR2RGB)
        for obj_id in (a, b):
            f = next(f for f, objs in seq.frames.items() if any(o.obj_id == obj_id and o.area() > 60 for o in objs))
            o = next(o for o in seq.frames[f] if o.obj_id == obj_id)
            colours[obj_id] = img_of(f)[o.decode().astype(bool)].mean(axis=0)
        assert np.abs(colours[a] - colours[b]).max() < 25


def test_window_dataset_loads(dataset: Path) -> None:
    from segtrack.data.window_dataset import MotsWindowDataset

    ds = MotsWindowDataset(dataset, dataset / "seqmaps" / "val.seqmap", window=4, stride=4)
    assert len(ds) == FRAMES // 4
    images, targets, info = ds[1]
    assert tuple(images.shape) == (4, 3, H, W) and float(images.max()) <= 1.0
    assert info["sequence"] == "0003" and info["frames"] == [4, 5, 6, 7]
    assert all(set(t["labels"].tolist()) <= {1, 2} for t in targets)
    assert all(tuple(t["masks"].shape[1:]) == (H, W) for t in targets)


def test_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown option"):
        generate_procedural(tmp_path / "x", sequences=1, frames=2, colour="red")
    with pytest.raises(ValueError, match="frames"):
        generate_procedural(tmp_path / "x", sequences=1, frames=0)
    generate_procedural(tmp_path / "y", sequences=1, frames=2)
    with pytest.raises(FileExistsError):
        generate_procedural(tmp_path / "y", sequences=1, frames=2)
    generate_procedural(tmp_path / "y", sequences=1, frames=3, overwrite=True)
    assert len(list((tmp_path / "y" / "image_02" / "0000").glob("*.png"))) == 3
    assert not (tmp_path / "y" / "seqmaps" / "train.seqmap").exists()  # one sequence: val only
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp dirs left


def test_cli_and_preview(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out, png = tmp_path / "cli", tmp_path / "sheet.png"
    rc = main(["synth", "procedural", "--out", str(out), "--sequences", "1", "--frames", "6", "--height", "64",
               "--width", "128", "--seed", "2", "--preview", str(png)])
    assert rc == 0
    assert "6 frames" in capsys.readouterr().out
    sheet = cv2.imread(str(png))
    # 6 tiles of 128 px enlarged x4 (>= 480 px each) fit 3 per 1600-px row: 2 rows.
    assert sheet.shape[1] == 3 * (512 + 4) + 4 and sheet.shape[0] == 2 * (256 + 4) + 4
    assert main(["synth", "procedural", "--out", str(out), "--frames", "6"]) == 2  # exists, no --overwrite
    p2 = write_preview(out, tmp_path / "one.png", sequence="0000", frames=1)
    assert cv2.imread(str(p2)).shape == (256 + 8, 512 + 8, 3)
    with pytest.raises(FileNotFoundError):
        write_preview(out, tmp_path / "none.png", sequence="0042")
