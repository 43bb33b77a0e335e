"""The motion split of the classic tracker: a region holding two objects that move apart is cut in two."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from segtrack.classic import ClassicConfig, track_classic_source
from segtrack.classic.blobs import blob_from_mask, extract_blobs
from segtrack.classic.config import BlobConfig, ClassicConfigError, SplitConfig
from segtrack.classic.grouping import two_means
from segtrack.classic.motion import MotionField, needs_flow, split_by_motion, split_mask
from segtrack.data import PEDESTRIAN
from segtrack.data.mots_txt import read_mots_txt
from pycocotools import mask as mask_utils

H, W = 96, 192


def scene(frames: int, objects: list[dict], lead: int = 0, seed: int = 0) -> tuple[list[np.ndarray], list[list[np.ndarray]]]:
    """Frames of textured rectangles ``{x, y, w, h, vx, colour}`` over a textured background (later ones in front).

    Each object carries its own texture (it moves with the object, so optical flow sees it).
    The first ``lead`` frames show the empty scene. Returns the RGB frames and each frame's masks.
    """
    rng = np.random.default_rng(seed)
    base = cv2.resize(rng.uniform(60, 180, (H // 4, W // 4, 3)).astype(np.float32), (W, H))
    textures = [np.float32(o["colour"]) + cv2.resize(rng.uniform(-40, 40, (o["h"] // 2, o["w"] // 2, 3)).astype(np.float32),
                                                      (o["w"], o["h"]), interpolation=cv2.INTER_NEAREST) for o in objects]
    noise = np.random.default_rng(seed + 1)
    images, truth = [], []
    for t in range(frames):
        img = base.copy()
        masks: list[np.ndarray] = []
        for o, tex in zip(objects, textures):
            if t < lead:
                masks.append(np.zeros((H, W), bool))
                continue
            x = int(round(o["x"] + o["vx"] * (t - lead)))
            m = np.zeros((H, W), bool)
            x0, x1 = max(0, x), min(W, x + o["w"])
            m[o["y"]:o["y"] + o["h"], x0:x1] = True
            img[o["y"]:o["y"] + o["h"], x0:x1] = tex[:, x0 - x:x1 - x]
            for other in masks:
                other &= ~m
            masks.append(m)
        img += noise.normal(0, 2.0, img.shape)
        images.append(np.clip(img, 0, 255).astype(np.uint8))
        truth.append(masks)
    return images, truth


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def flow_of(images: list[np.ndarray], k: int) -> np.ndarray:
    field = MotionField()
    field.next(cv2.cvtColor(images[k - 1], cv2.COLOR_RGB2GRAY))
    flow = field.next(cv2.cvtColor(images[k], cv2.COLOR_RGB2GRAY))
    assert flow is not None and flow.shape == (H, W, 2)
    return flow


A = {"x": 40, "y": 30, "w": 40, "h": 24, "vx": 3.0, "colour": (200, 60, 60)}
B = {"x": 80, "y": 36, "w": 40, "h": 24, "vx": -3.0, "colour": (60, 190, 70)}  # touches A from the first frame, in front of it


def test_two_touching_objects_moving_apart_are_split_into_their_masks():
    images, truth = scene(4, [A, B])
    union = truth[1][0] | truth[1][1]
    parts = split_mask(union, flow_of(images, 1), SplitConfig(), 1.0)
    assert len(parts) == 2
    assert not (parts[0] & parts[1]).any() and np.array_equal(parts[0] | parts[1], union)
    best = sorted(max(iou(p, m) for p in parts) for m in truth[1])
    assert best[0] >= 0.75, best  # the whole region matches the smaller one at IoU 0.3


def test_objects_moving_alike_or_alone_stay_whole():
    images, truth = scene(4, [A, dict(B, vx=3.0)])  # same velocity: one rigid region
    union = truth[1][0] | truth[1][1]
    assert len(split_mask(union, flow_of(images, 1), SplitConfig(), 1.0)) == 1
    images, truth = scene(4, [A])
    assert len(split_mask(truth[1][0], flow_of(images, 1), SplitConfig(), 1.0)) == 1
    # A difference below min_speed_difference is not enough.
    images, truth = scene(4, [A, B])
    union = truth[1][0] | truth[1][1]
    assert len(split_mask(union, flow_of(images, 1), SplitConfig(min_speed_difference=20.0), 1.0)) == 1


def test_split_by_motion_keeps_small_regions_and_gives_blobs_of_the_parts():
    images, truth = scene(4, [A, B])
    flow = flow_of(images, 1)
    union = blob_from_mask(truth[1][0] | truth[1][1])
    small = blob_from_mask(truth[1][0])
    cfg = SplitConfig(min_region_area=union.area)
    assert needs_flow([union], cfg) and not needs_flow([small], cfg)
    out = split_by_motion([small, union], flow, cfg, 1.0)
    assert out[0] is small and len(out) == 3
    for part in out[1:]:
        assert part.area == int(part.mask.sum()) and part.box[2] > part.box[0]
    # keep_pedestrians: a region already classified a pedestrian is left whole.
    union.class_id = PEDESTRIAN
    assert len(split_by_motion([union], flow, cfg, 1.0)) == 2
    assert split_by_motion([union], flow, SplitConfig(min_region_area=union.area, keep_pedestrians=True), 1.0) == [union]
    assert split_by_motion([union], None, cfg, 1.0) == [union]
    assert split_by_motion([union], flow, SplitConfig(enabled=False), 1.0) == [union]


def test_blob_from_mask_matches_extract_blobs():
    images, truth = scene(2, [A])
    (blob,) = extract_blobs(truth[0][0], (H, W), BlobConfig(open_size=0, close_size=0))
    same = blob_from_mask(truth[0][0])
    assert np.array_equal(same.mask, blob.mask) and np.array_equal(same.box, blob.box)
    assert same.area == blob.area and np.allclose(same.center, blob.center) and same.rect == blob.rect
    with pytest.raises(ValueError, match="empty mask"):
        blob_from_mask(np.zeros((H, W), bool))


def test_two_means_is_deterministic_and_separates_two_groups():
    vectors = np.concatenate([np.tile([3.0, 0.0], (30, 1)), np.tile([-3.0, 0.2], (10, 1))])
    labels, centres = two_means(vectors)
    assert labels.sum() in (10, 30) and len(set(labels[:30])) == 1 and len(set(labels[30:])) == 1
    assert np.allclose(sorted(centres[:, 0]), [-3.0, 3.0])


def _tracks(tmp_path: Path, images: list[np.ndarray], bootstrap: int, split: bool, name: str) -> dict[int, dict[int, np.ndarray]]:
    folder = tmp_path / name / "seq"
    folder.mkdir(parents=True)
    for i, img in enumerate(images):
        cv2.imwrite(str(folder / f"{i:06d}.png"), img[:, :, ::-1])
    cfg = ClassicConfig.from_dict({"background": {"bootstrap_frames": bootstrap}, "split": {"enabled": split}})
    track_classic_source(folder, tmp_path / name / "out", cfg, write_video=False, progress=False)
    seq = read_mots_txt(tmp_path / name / "out" / "seq.txt")
    return {f: {o.obj_id: mask_utils.decode({"size": [o.height, o.width], "counts": o.rle.encode()}).astype(bool)
                for o in objs} for f, objs in seq.frames.items()}


def test_objects_touching_from_the_first_frame_get_their_own_tracks(tmp_path):
    # Two cars, one half behind the other when the clip starts, drive apart; the camera ran
    # before they came (10 empty frames), so the background is clean and the only problem is
    # the merged region.
    a = dict(A, x=50, vx=-1.5)
    b = dict(B, x=62, vx=1.5)
    images, truth = scene(30, [a, b], lead=10)
    touching = [f for f in range(10, 30) if cv2.connectedComponents((truth[f][0] | truth[f][1]).astype(np.uint8))[0] == 2]
    assert len(touching) >= 8  # the two regions really are one for a while
    for split, expect in ((True, 2), (False, 1)):
        out = _tracks(tmp_path, images, 10, split, f"split_{split}")
        # While they still touch, from their 6th frame on (the first has no flow, the merged
        # region's target is confirmed first, the split-off part then needs n_init frames): how
        # many objects have a mask of their own.
        found = [sum(any(iou(m, t) >= 0.5 for m in out.get(f, {}).values()) for t in truth[f]) for f in touching[5:]]
        assert len(found) >= 4
        if expect == 2:
            assert min(found) == 2, found
        else:
            assert max(found) <= 1, found


def test_bad_split_settings_are_refused():
    for key, value, message in (("min_share", 0.7, "split.min_share"), ("max_parts", 1, "split.max_parts"),
                                ("min_speed_difference", 0, "split.min_speed_difference")):
        with pytest.raises(ClassicConfigError, match=message):
            ClassicConfig.from_dict({"split": {key: value}})
