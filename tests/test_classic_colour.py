"""The colour split (segtrack.classic.colour): touching objects of different paint are cut apart,
one object (a car's body and windows, a person's shirt and trousers) is not.

The objects are the procedural dataset's own sprites (segtrack.synth.shapes) over its road
background, so the colours, windows, wheels and texture are those the benchmark scores.
"""

from __future__ import annotations

import numpy as np
import pytest

from segtrack.classic import ClassicConfig, ClassicConfigError, track_classic_source
from segtrack.classic.blobs import blob_from_mask
from segtrack.classic.colour import column_overlap, split_by_colour, split_mask_by_colour
from segtrack.classic.config import ColourSplitConfig
from segtrack.data import CAR, PEDESTRIAN
from segtrack.data.mots_txt import read_mots_txt
from segtrack.synth.shapes import car_sprite, pedestrian_sprite
from segtrack.synth.textures import Appearance, road_background, sample_appearance

H, W = 128, 256
#: The split switched on, at its tuned thresholds (the shipped default leaves it off).
ON = ColourSplitConfig(enabled=True)
RED, GREEN, BLUE = (200, 40, 40), (40, 170, 60), (50, 80, 200)


def look(class_id: int, colour: tuple[int, int, int], seed: int = 0) -> Appearance:
    """The sampled look of a car (body colour ``colour``) or a pedestrian (shirt ``colour``)."""
    app = sample_appearance(np.random.default_rng(seed), class_id)
    colours = app.colors.copy()
    colours[0 if class_id == CAR else 1] = colour
    return Appearance(app.class_id, colours, app.texture, app.texture_amp, app.stripe)


def draw(objects: list[tuple[int, Appearance, int, int, int, int]], seed: int = 0) -> tuple[np.ndarray, list[np.ndarray]]:
    """``(class, look, x, bottom_y, width, height)`` sprites painted in order (later ones in front) on
    the road background: the RGB frame and each object's visible mask."""
    image = road_background(np.random.default_rng(seed), H, W).astype(np.float32)
    masks: list[np.ndarray] = []
    for class_id, app, x, bottom, width, height in objects:
        if class_id == CAR:
            m, rgb = car_sprite(width, height, app, 1)
        else:
            m, rgb = pedestrian_sprite(width, height, app, 0.5)
        y = bottom - m.shape[0]
        full = np.zeros((H, W), bool)
        full[y:bottom, x:x + m.shape[1]] = m
        image[y:bottom, x:x + m.shape[1]][m] = rgb[m]
        for other in masks:
            other &= ~full
        masks.append(full)
    return np.clip(image, 0, 255).astype(np.uint8), masks


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def best_ious(parts: list[np.ndarray], truth: list[np.ndarray]) -> list[float]:
    return sorted(max(iou(p, m) for p in parts) for m in truth)


def test_two_touching_cars_of_different_paint_are_cut_into_their_masks():
    image, truth = draw([(CAR, look(CAR, RED), 40, 100, 60, 26), (CAR, look(CAR, GREEN, 1), 98, 100, 60, 26)])
    union = truth[0] | truth[1]
    parts = split_mask_by_colour(union, image, ON, ON.max_column_overlap_car)
    assert len(parts) == 2
    assert not (parts[0] & parts[1]).any() and np.array_equal(parts[0] | parts[1], union)
    assert best_ious(parts, truth)[0] >= 0.8, best_ious(parts, truth)


def test_a_car_behind_a_car_of_other_paint_is_cut_too():
    # The far car stands higher up and is half hidden: its columns overlap the near one's.
    image, truth = draw([(CAR, look(CAR, BLUE, 2), 70, 88, 54, 24), (CAR, look(CAR, RED), 40, 104, 64, 28)])
    union = truth[0] | truth[1]
    parts = split_mask_by_colour(union, image, ON, ON.max_column_overlap_car)
    assert len(parts) == 2
    assert best_ious(parts, truth)[0] >= 0.7, best_ious(parts, truth)


@pytest.mark.parametrize("seed", range(6))
def test_one_car_stays_whole_whatever_its_look(seed: int):
    # Body, dark bluish windows, black wheels, headlight, texture and stripes: one object.
    app = sample_appearance(np.random.default_rng(100 + seed), CAR)
    image, truth = draw([(CAR, app, 60, 104, 80, 34)], seed=seed)
    cfg = ON
    assert len(split_mask_by_colour(truth[0], image, cfg, cfg.max_column_overlap_car)) == 1


@pytest.mark.parametrize("seed", range(6))
def test_one_pedestrian_stays_whole(seed: int):
    # Shirt and trousers differ in colour but are stacked; a pedestrian region is cut side by side only.
    app = sample_appearance(np.random.default_rng(200 + seed), PEDESTRIAN)
    image, truth = draw([(PEDESTRIAN, app, 100, 110, 22, 56)], seed=seed)
    blob = blob_from_mask(truth[0])
    blob.class_id = PEDESTRIAN
    assert split_by_colour([blob], image, ON) == [blob]


def test_one_colour_grey_paint_and_small_regions_stay_whole():
    # Two cars of the same paint touching: colour cannot tell them apart (the motion split may).
    image, truth = draw([(CAR, look(CAR, RED), 40, 100, 60, 26), (CAR, look(CAR, RED, 1), 98, 100, 60, 26)])
    cfg = ON
    assert len(split_mask_by_colour(truth[0] | truth[1], image, cfg, cfg.max_column_overlap_car)) == 1
    # Grey paint: too few coloured pixels to vote.
    image, truth = draw([(CAR, look(CAR, (128, 128, 128)), 40, 100, 60, 26), (CAR, look(CAR, (200, 200, 200), 1), 98, 100, 60, 26)])
    assert len(split_mask_by_colour(truth[0] | truth[1], image, cfg, cfg.max_column_overlap_car)) == 1
    # Below min_region_area nothing is tried.
    image, truth = draw([(CAR, look(CAR, RED), 40, 100, 60, 26), (CAR, look(CAR, GREEN, 1), 98, 100, 60, 26)])
    blob = blob_from_mask(truth[0] | truth[1])
    assert split_by_colour([blob], image, ColourSplitConfig(enabled=True, min_region_area=blob.area + 1)) == [blob]
    assert split_by_colour([blob], image, ColourSplitConfig(enabled=False)) == [blob]


def test_column_overlap_is_a_share_of_the_narrower_group():
    assert column_overlap(np.arange(0, 50), np.arange(50, 100)) == 0.0
    assert column_overlap(np.arange(0, 100), np.arange(20, 60)) == pytest.approx(1.0)
    # Middle 80%: columns 10-90 against 70-150, 20 of 80 shared.
    assert column_overlap(np.arange(0, 100), np.arange(60, 160)) == pytest.approx(0.25, abs=0.01)


def test_two_cars_driving_together_get_one_track_each(tmp_path):
    # Same speed and touching all along: the motion split cannot cut them, the colour split does.
    empty, _ = draw([])
    frames, truth = [empty] * 3, [[]] * 3  # the background starts from these
    for t in range(12):
        image, masks = draw([(CAR, look(CAR, RED), 20 + 4 * t, 100, 60, 26), (CAR, look(CAR, GREEN, 1), 78 + 4 * t, 100, 60, 26)])
        frames.append(image)
        truth.append(masks)
    folder = tmp_path / "frames"
    folder.mkdir()
    import cv2

    for k, image in enumerate(frames):
        cv2.imwrite(str(folder / f"{k:06d}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    cfg = {"background": {"bootstrap_frames": 3}, "tracker": {"n_init": 1}}
    for enabled, expected in ((True, 2), (False, 1)):
        out = tmp_path / f"out_{enabled}"
        track_classic_source(folder, out, {**cfg, "colour_split": {"enabled": enabled}}, write_video=False, progress=False)
        seq = read_mots_txt(out / "frames.txt")
        last = [o for o in seq.objects() if o.frame == 14]
        assert len(last) == expected, [o.obj_id for o in last]
        if enabled:
            assert best_ious([o.decode().astype(bool) for o in last], truth[14])[0] >= 0.8
            assert len({o.obj_id for o in seq.objects()}) == 2  # the same two ids all along


def test_colour_split_settings_are_checked():
    for key, value in (("min_share", 0.7), ("max_parts", 1), ("max_column_overlap_car", 1.5), ("min_chroma", -1.0)):
        with pytest.raises(ClassicConfigError, match=f"colour_split.{key}"):
            ClassicConfig.from_dict({"colour_split": {key: value}})
    with pytest.raises(ClassicConfigError, match="colour_split.wobble"):
        ClassicConfig.from_dict({"colour_split": {"wobble": 1}})
