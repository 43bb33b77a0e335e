"""Window dataset and augmentation on a tiny dataset written in the KITTI MOTS layout."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from segtrack.data import (
    CAR,
    IGNORE,
    PEDESTRIAN,
    DatasetLayoutError,
    MotsFormatError,
    MotsObject,
    SeqmapEntry,
    encode_mask,
    write_mots_txt,
)
from segtrack.data.augment import AugmentParams, WindowAugment, boxes_from_masks
from segtrack.data.window_dataset import MotsWindowDataset, WindowSpec, collate_windows, window_starts

H, W = 24, 32


def _rect(y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
    m = np.zeros((H, W), np.uint8)
    m[y0:y1, x0:x1] = 1
    return m


def _make_dataset(root: Path, frames: dict[str, int], static: bool = False) -> None:
    """Sequences of random images; a moving car, a pedestrian, a 1-pixel car, an ignore region.

    With ``static`` every frame has the same image and the same masks.
    """
    rng = np.random.default_rng(0)
    for name, count in frames.items():
        objects: list[MotsObject] = []
        img_dir = root / "image_02" / name
        img_dir.mkdir(parents=True)
        base = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
        for f in range(count):
            shift = 0 if static else f
            image = base if static else rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
            cv2.imwrite(str(img_dir / f"{f:06d}.png"), image)
            objects += [
                MotsObject(f, 1001, CAR, H, W, encode_mask(_rect(2, 9, 1 + shift, 11 + shift))),
                MotsObject(f, 2003, PEDESTRIAN, H, W, encode_mask(_rect(12, 22, 20, 24))),
                MotsObject(f, 1002, CAR, H, W, encode_mask(_rect(1, 2, 29, 30))),  # one pixel
                MotsObject(f, 10000, IGNORE, H, W, encode_mask(_rect(20, 24, 0, 6))),
            ]
        write_mots_txt(root / "instances_txt" / f"{name}.txt", objects)


@pytest.fixture(scope="module")
def dataset_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("kitti_tiny")
    _make_dataset(root, {"0000": 7, "0001": 3})
    return root


def test_window_starts_cover_tail_and_short_sequences() -> None:
    assert window_starts(0, 6, 4, 2, False) == [(0, 4), (2, 4), (3, 4)]  # tail window shifted to end at 6
    assert window_starts(0, 6, 4, 2, True) == [(0, 4), (2, 4)]
    assert window_starts(0, 7, 4, 2, False) == [(0, 4), (2, 4), (4, 4)]  # already covered: nothing added
    assert window_starts(5, 7, 4, 1, False) == [(5, 3)]  # short sequence: one shorter window
    assert window_starts(5, 7, 4, 1, True) == []


def test_windows_shapes_dtypes_and_content(dataset_root: Path) -> None:
    ds = MotsWindowDataset(dataset_root, window=4, stride=2)
    assert [(w.sequence, w.frames) for w in ds.windows] == [
        ("0000", (0, 1, 2, 3)),
        ("0000", (2, 3, 4, 5)),
        ("0000", (3, 4, 5, 6)),
        ("0001", (0, 1, 2)),
    ]
    images, targets, info = ds[1]
    assert info == {"sequence": "0000", "frames": [2, 3, 4, 5]}
    assert images.shape == (4, 3, H, W) and images.dtype == torch.float32
    bgr = cv2.imread(str(dataset_root / "image_02" / "0000" / "000002.png"))
    expected = torch.from_numpy(bgr[:, :, ::-1].transpose(2, 0, 1).astype(np.float32) / 255)
    torch.testing.assert_close(images[0], expected)  # RGB, [0, 1]
    assert len(targets) == 4
    t = targets[0]
    assert t["boxes"].dtype == torch.float32 and t["labels"].dtype == torch.int64
    assert t["masks"].dtype == torch.uint8 and t["track_ids"].dtype == torch.int64
    assert t["masks"].shape == (3, H, W) and t["ignore_mask"].shape == (H, W)
    assert t["track_ids"].tolist() == [1001, 2003, 1002] and t["labels"].tolist() == [1, 2, 1]
    # frame 2: the car spans rows 2..8, columns 3..12 -> edge box (3, 2, 13, 9)
    assert t["boxes"].tolist() == [[3, 2, 13, 9], [20, 12, 24, 22], [29, 1, 30, 2]]
    assert torch.equal(t["masks"][0], torch.from_numpy(_rect(2, 9, 3, 13)))
    assert torch.equal(t["ignore_mask"], torch.from_numpy(_rect(20, 24, 0, 6)))
    short_images, short_targets, short_info = ds[3]
    assert short_images.shape[0] == 3 and len(short_targets) == 3 and short_info["frames"] == [0, 1, 2]


def test_flip_is_consistent(dataset_root: Path) -> None:
    ds = MotsWindowDataset(dataset_root, window=2)
    spec = WindowSpec("0000", (4, 5))
    plain_images, plain, _ = ds.load_window(spec, AugmentParams())
    flip_images, flipped, _ = ds.load_window(spec, AugmentParams(hflip=True))
    assert torch.equal(flip_images, plain_images.flip(-1))
    for a, b in zip(plain, flipped):
        assert torch.equal(b["masks"], a["masks"].flip(-1))
        assert torch.equal(b["ignore_mask"], a["ignore_mask"].flip(-1))
        x1, y1, x2, y2 = a["boxes"].unbind(1)
        assert torch.equal(b["boxes"], torch.stack([W - x2, y1, W - x1, y2], 1))
        assert torch.equal(b["track_ids"], a["track_ids"])


def test_augmentation_identical_across_window(tmp_path: Path) -> None:
    _make_dataset(tmp_path, {"0000": 4}, static=True)
    augment = WindowAugment(hflip_prob=0.5, scale_range=(0.6, 1.4), brightness=0.3, gamma=0.3, seed=7)
    ds = MotsWindowDataset(tmp_path, window=4, augment=augment)
    seen_sizes = set()
    for _ in range(12):
        images, targets, _ = ds[0]
        # Every frame of the static sequence must come out identical: one draw per window.
        for t in range(1, 4):
            assert torch.equal(images[t], images[0])
            for key in ("boxes", "masks", "track_ids", "ignore_mask"):
                assert torch.equal(targets[t][key], targets[0][key])
        seen_sizes.add(tuple(images.shape[-2:]))
        for t in targets:  # boxes always agree with the transformed masks
            boxes, nonempty = boxes_from_masks(t["masks"].numpy())
            assert nonempty.all() and np.array_equal(boxes, t["boxes"].numpy())
    assert len(seen_sizes) > 3  # the scale really varies between windows


def test_seeded_augment_is_reproducible_and_varied() -> None:
    a, b = WindowAugment(seed=3), WindowAugment(seed=3)
    draws = [a.sample() for _ in range(50)]
    assert draws == [b.sample() for _ in range(50)]
    assert {d.hflip for d in draws} == {True, False}
    assert all(0.8 <= d.scale <= 1.2 and 0.8 <= d.brightness <= 1.2 and 0.8 <= d.gamma <= 1.2 for d in draws)
    assert draws != [WindowAugment(seed=4).sample() for _ in range(50)]
    with pytest.raises(ValueError, match="scale_range"):
        WindowAugment(scale_range=(1.2, 0.8))


def test_photometry_and_scale(dataset_root: Path) -> None:
    ds = MotsWindowDataset(dataset_root, window=1)
    spec = WindowSpec("0000", (0,))
    plain = ds.load_window(spec)[0]
    dark = ds.load_window(spec, AugmentParams(brightness=0.5))[0]
    torch.testing.assert_close(dark, plain * 0.5)
    gamma = ds.load_window(spec, AugmentParams(gamma=2.0))[0]
    torch.testing.assert_close(gamma, plain**2)
    big_images, big_targets, _ = ds.load_window(spec, AugmentParams(scale=2.0))
    assert big_images.shape[-2:] == (2 * H, 2 * W)
    assert big_targets[0]["boxes"][0].tolist() == [2, 4, 22, 18]  # car box (1, 2, 11, 9) doubled
    assert int(big_targets[0]["masks"][0].sum()) == 4 * int(_rect(2, 9, 1, 11).sum())


def test_objects_that_vanish_are_dropped(dataset_root: Path) -> None:
    # max_size shrinks 32 -> 8 columns (factor 1/4); the 1-pixel car at (1, 29) is never sampled.
    ds = MotsWindowDataset(dataset_root, window=1, max_size=8)
    images, targets, _ = ds[0]
    assert images.shape[-2:] == (6, 8)
    assert targets[0]["track_ids"].tolist() == [1001, 2003]
    assert targets[0]["masks"].shape == (2, 6, 8) and targets[0]["boxes"].shape == (2, 4)


def test_missing_image_dir(tmp_path: Path) -> None:
    _make_dataset(tmp_path, {"0000": 2})
    (tmp_path / "instances_txt" / "0005.txt").write_text((tmp_path / "instances_txt" / "0000.txt").read_text())
    with pytest.raises(DatasetLayoutError, match=r"image_02/0005: image folder of sequence 0005 not found.*image_02/<seq>/<frame:06d>\.png"):
        MotsWindowDataset(tmp_path, window=2)
    # A seqmap range beyond the images names the first missing frame.
    with pytest.raises(DatasetLayoutError, match=r"2 frame image\(s\) missing, first 000002\.png"):
        MotsWindowDataset(tmp_path, [SeqmapEntry("0000", 0, 3)], window=2)


def test_frames_without_objects(tmp_path: Path) -> None:
    _make_dataset(tmp_path, {"0000": 2})
    ignore_only = [MotsObject(f, 10000, IGNORE, H, W, encode_mask(_rect(0, 3, 0, 4))) for f in range(2)]
    write_mots_txt(tmp_path / "instances_txt" / "0000.txt", ignore_only)
    ds = MotsWindowDataset(tmp_path, window=2)
    for params in (AugmentParams(), AugmentParams(hflip=True, scale=0.5)):
        images, targets, _ = ds.load_window(ds.windows[0], params)
        h, w = images.shape[-2:]
        for t in targets:
            assert t["masks"].shape == (0, h, w) and t["boxes"].shape == (0, 4)
            assert t["labels"].shape == (0,) and t["track_ids"].shape == (0,)
            # nearest at 1/2 samples source rows/cols 1, 3, ...: rows 0..2 x cols 0..3 -> 1 x 2
            assert int(t["ignore_mask"].sum()) == (2 if params.hflip else 12)
    assert torch.equal(targets[0]["ignore_mask"][:1, -2:], torch.ones(1, 2, dtype=torch.uint8))


def test_image_size_must_match(tmp_path: Path) -> None:
    _make_dataset(tmp_path, {"0000": 2})
    cv2.imwrite(str(tmp_path / "image_02" / "0000" / "000001.png"), np.zeros((H, W + 2, 3), np.uint8))
    ds = MotsWindowDataset(tmp_path, window=2)
    with pytest.raises(MotsFormatError, match=r"000001\.png: image is 24x34 but sequence 0000 is 24x32"):
        ds[0]


def test_collate_in_dataloader(dataset_root: Path) -> None:
    ds = MotsWindowDataset(dataset_root, window=3, stride=3, max_size=16)
    loader = torch.utils.data.DataLoader(ds, batch_size=2, collate_fn=collate_windows)
    batch = next(iter(loader))
    assert isinstance(batch, list) and len(batch) == 2
    assert [info["frames"] for _, _, info in batch] == [[0, 1, 2], [3, 4, 5]]
    assert batch[0][0].shape == (3, 3, 12, 16)
