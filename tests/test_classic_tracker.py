"""The classic fixed-camera tracker on synthetic scenes whose tracks are known exactly."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from segtrack.classic import ClassicConfig, track_classic_source
from segtrack.data import CAR, PEDESTRIAN
from segtrack.data.mots_txt import read_mots_txt
from pycocotools import mask as mask_utils

H, W = 96, 192


def background(seed: int = 0) -> np.ndarray:
    """A textured, static scene (smoothed noise), RGB uint8."""
    rng = np.random.default_rng(seed)
    noise = rng.uniform(60, 180, size=(H // 4, W // 4, 3)).astype(np.float32)
    return cv2.resize(noise, (W, H), interpolation=cv2.INTER_LINEAR).astype(np.uint8)


def render(
    frames: int, objects: list[dict], seed: int = 0, noise: float = 2.0, lead: int = 0
) -> tuple[list[np.ndarray], list[dict[int, np.ndarray]]]:
    """Frames with solid rectangles: each object ``{x, y, w, h, vx, vy, colour}`` (later objects paint over).

    The first ``lead`` frames show the empty scene (a camera that ran before the objects came).
    """
    rng = np.random.default_rng(seed + 1)
    base = background(seed).astype(np.float32)
    images, truth = [], []
    for t in range(frames):
        img = base.copy()
        masks = {}
        for k, o in enumerate(objects if t >= lead else []):
            t_obj = t - lead
            x, y = int(round(o["x"] + o["vx"] * t_obj)), int(round(o["y"] + o["vy"] * t_obj))
            m = np.zeros((H, W), bool)
            m[max(0, y):max(0, y + o["h"]), max(0, x):max(0, x + o["w"])] = True
            for other in masks.values():
                other &= ~m
            img[m] = o["colour"]
            masks[k] = m
        img += rng.normal(0, noise, img.shape)
        images.append(np.clip(img, 0, 255).astype(np.uint8))
        truth.append({k: m for k, m in masks.items() if m.any()})
    return images, truth


def write_folder(path: Path, images: list[np.ndarray]) -> Path:
    path.mkdir(parents=True)
    for i, img in enumerate(images):
        cv2.imwrite(str(path / f"{i:06d}.png"), img[:, :, ::-1])
    return path


def run(tmp_path: Path, images: list[np.ndarray], bootstrap: int | None = None, **tracker: object) -> tuple[dict, dict[int, dict[int, tuple[int, np.ndarray]]]]:
    """Track a folder of frames; returns the summary and ``{frame: {track id: (class, mask)}}``."""
    cfg = ClassicConfig.from_dict({"background": {"bootstrap_frames": len(images) if bootstrap is None else bootstrap}, "tracker": dict(tracker)})
    source = write_folder(tmp_path / "seq", images)
    summary = track_classic_source(source, tmp_path / "out", cfg, write_video=False, progress=False)
    seq = read_mots_txt(tmp_path / "out" / "seq.txt")
    out = {f: {o.obj_id: (o.class_id, _decode(o)) for o in objs}
           for f, objs in seq.frames.items()}
    return summary, out


def _decode(obj) -> np.ndarray:
    return mask_utils.decode({"size": [obj.height, obj.width], "counts": obj.rle.encode()}).astype(bool)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def match_ids(out: dict, truth: list[dict[int, np.ndarray]], min_iou: float = 0.5) -> dict[int, set[int]]:
    """For each true object, the set of track ids that covered it (IoU >= min_iou)."""
    seen: dict[int, set[int]] = {}
    for f, objs in enumerate(truth):
        for k, m in objs.items():
            for tid, (_, mask) in out.get(f, {}).items():
                if iou(mask, m) >= min_iou:
                    seen.setdefault(k, set()).add(tid)
    return seen


CAR_OBJ = {"x": 10, "y": 30, "w": 24, "h": 10, "vx": 3.0, "vy": 0.0, "colour": (230, 40, 40)}
PED_OBJ = {"x": 150, "y": 50, "w": 6, "h": 18, "vx": -1.0, "vy": 0.0, "colour": (30, 30, 220)}


@pytest.mark.parametrize("backfill", [False, True])
def test_known_moving_blobs_give_exact_tracks(tmp_path, backfill):
    images, truth = render(40, [CAR_OBJ, PED_OBJ])
    summary, out = run(tmp_path, images, n_init=2, backfill=backfill)
    ids = {tid for objs in out.values() for tid in objs}
    assert ids == {1, 2}
    assert summary["tracks"] == {"car": 1, "pedestrian": 1}
    # n_init = 2: confirmed in the second frame; with backfill the first frame is written too.
    first = 0 if backfill else 1
    for f in range(first, 40):
        assert set(out[f]) == {1, 2}, f
        by_class = {cls: mask for cls, mask in out[f].values()}
        assert iou(by_class[CAR], truth[f][0]) >= 0.9, f
        assert iou(by_class[PEDESTRIAN], truth[f][1]) >= 0.8, f
    assert backfill or 0 not in out  # not yet confirmed in the first frame
    assert summary["sequences"]["seq"]["track_lengths"] == {"1": 40 - first, "2": 40 - first}


@pytest.mark.parametrize("n_init", [2, 3, 4])
def test_backfill_writes_a_confirmed_targets_first_frames_and_never_a_short_flash(tmp_path, n_init):
    # The car drives all along; a second object shows for n_init - 1 frames only (from frame 10).
    flash = {"x": 120, "y": 60, "w": 20, "h": 10, "vx": 0.0, "vy": 0.0, "colour": (40, 200, 60)}
    images, truth = render(30, [CAR_OBJ])
    shown, _ = render(30, [CAR_OBJ, flash])
    images = images[:10] + shown[10:10 + n_init - 1] + images[10 + n_init - 1:]
    summary, out = run(tmp_path, images, n_init=n_init, backfill=True)
    assert {tid for objs in out.values() for tid in objs} == {1}
    assert sorted(out) == list(range(30))  # from frame 0 on, though confirmed in frame n_init - 1
    for f in range(30):
        assert iou(out[f][1][1], truth[f][0]) >= 0.9, f
    _, plain = run(tmp_path / "plain", images, n_init=n_init, backfill=False)
    assert sorted(plain) == list(range(n_init - 1, 30))


@pytest.mark.parametrize("association,mean_shift", [("hungarian", True), ("hungarian", False), ("jpda", True), ("jpda", False)])
def test_two_blobs_merge_and_split_keep_their_ids(tmp_path, association, mean_shift):
    # Two cars on the same row drive towards each other; their regions are one blob for ~6 frames.
    # Both cross the middle, so the clip starts with 15 frames of the empty scene: a median over
    # the clip alone would see a car at the crossing point in half the frames.
    a = {"x": 20, "y": 40, "w": 24, "h": 12, "vx": 2.5, "vy": 0.0, "colour": (230, 40, 40)}
    b = {"x": 150, "y": 42, "w": 24, "h": 12, "vx": -2.5, "vy": 0.0, "colour": (40, 200, 60)}
    images, truth = render(55, [a, b], lead=15)
    merged = [f for f, objs in enumerate(truth) if len(objs) == 2 and cv2.connectedComponents(
        (objs[0] | objs[1] | cv2.dilate((objs[0] | objs[1]).astype(np.uint8), np.ones((3, 3))).astype(bool)).astype(np.uint8))[0] == 2]
    assert len(merged) >= 4  # the scene really merges the two regions
    _, out = run(tmp_path, images, association=association, mean_shift=mean_shift)
    seen = match_ids(out, truth)
    # Each car is covered by one id over the whole sequence, and the ids differ.
    assert len(seen[0]) == 1 and len(seen[1]) == 1 and seen[0] != seen[1], seen
    assert {tid for objs in out.values() for tid in objs} == seen[0] | seen[1]
    # After the split (last 10 frames) both are back with their own masks.
    for f in range(45, 55):
        assert len(out[f]) == 2


def test_sudden_light_change_does_not_flood_the_output(tmp_path):
    # The camera watched the empty scene for 10 frames; the model starts from the first 15.
    images, truth = render(40, [CAR_OBJ], lead=10)
    # The scene darkens to 60 % at frame 20 and stays dark (a cloud, the camera's exposure).
    images = [img if t < 20 else (img.astype(np.float32) * 0.6).astype(np.uint8) for t, img in enumerate(images)]
    summary, out = run(tmp_path, images, bootstrap=15, n_init=2)
    assert {tid for objs in out.values() for tid in objs} == {1}
    # n_init 2 with backfill (the default): written from the car's first frame, 10.
    assert all(len(out[f]) == 1 and iou(out[f][1][1], truth[f][0]) >= 0.85 for f in range(10, 40))
    assert set(out) == set(range(10, 40))
    assert summary["sequences"]["seq"]["background_resets"] == 0  # the gain absorbed it: 0 frames to adapt


def test_camera_shake_does_not_flood_the_output(tmp_path):
    images, truth = render(40, [CAR_OBJ], lead=10)
    # The camera jumps 6 px right and 4 px down at frame 20 and stays there.
    images = [img if t < 20 else np.roll(img, (4, 6), axis=(0, 1)) for t, img in enumerate(images)]
    summary, out = run(tmp_path, images, bootstrap=15, n_init=2)
    seq = summary["sequences"]["seq"]
    # The shifted background explains the moved frame at once: 0 frames to adapt, no restart.
    assert seq["background_realignments"] == 1 and seq["background_resets"] == 0
    assert {tid for objs in out.values() for tid in objs} == {1}
    for f in range(11, 40):
        target = truth[f][0] if f < 20 else np.roll(truth[f][0], (4, 6), axis=(0, 1))
        assert len(out[f]) == 1 and iou(out[f][1][1], target) >= 0.85, f


def test_unexplained_change_restarts_the_model_for_one_frame(tmp_path):
    images, truth = render(40, [CAR_OBJ], lead=10)
    # A new scene at frame 20 (the camera turned): neither a gain nor a shift explains it.
    other = render(40, [], seed=7)[0]
    images = [img if t < 20 else np.where(truth[t][0][..., None], img, other[t]) for t, img in enumerate(images)]
    summary, out = run(tmp_path, images, bootstrap=15, n_init=2)
    assert summary["sequences"]["seq"]["background_resets"] == 1
    # The restart frame yields nothing; the next frames are compared against it, so at most the
    # car's newly uncovered pixels show, never the whole changed scene.
    assert 20 not in out
    for f in range(21, 40):
        assert all(mask.sum() <= 2 * truth[f][0].sum() for _, mask in out.get(f, {}).values()), f


def test_one_colour_video_gives_no_tracks(tmp_path):
    path = tmp_path / "grey.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (W, H))
    for _ in range(15):
        writer.write(np.full((H, W, 3), 128, np.uint8))
    writer.release()
    summary = track_classic_source(path, tmp_path / "out", progress=False)
    assert summary["frames"] == 15
    assert summary["tracks"] == {"car": 0, "pedestrian": 0}
    assert (tmp_path / "out" / "grey.txt").read_text() == ""
    assert (tmp_path / "out" / "grey_overlay.mp4").is_file()
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["method"] == "classic"


def test_zero_length_video_is_refused_and_writes_nothing(tmp_path):
    path = tmp_path / "empty.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (W, H))
    writer.release()
    with pytest.raises(ValueError, match="empty.mp4"):
        track_classic_source(path, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
