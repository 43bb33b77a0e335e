"""Masks as box crops: the same pixels, RLE strings, IoUs, disjoint masks and Kalman numbers as
the frame-array code they replace (which stays as the reference: mask_iou, make_disjoint,
pycocotools, the matrix-product Kalman formulas)."""

from __future__ import annotations

import pickle
from pathlib import Path

import cv2
import numpy as np
import pytest
from pycocotools import mask as mask_utils

from segtrack.data import encode_mask, read_mots_txt
from segtrack.pipeline.detections import CompactDetections
from segtrack.pipeline.overlay import OverlayRenderer, track_color
from segtrack.tracking import (
    FrameDetections,
    KalmanFilter,
    MaskCrop,
    TrackedObject,
    crop_iou,
    crops_from_masks,
    decode_rle,
    encode_crop,
    make_disjoint,
    make_disjoint_crops,
    overlapping_pairs,
    mask_iou,
    tracked_to_mots,
    xyxy_to_xyah,
)


def _random_masks(rng: np.random.Generator, n: int, height: int, width: int) -> np.ndarray:
    """Blobs, noise, empty masks and masks touching the frame's corners and edges."""
    masks = np.zeros((n, height, width), bool)
    for i in range(n):
        kind = i % 4
        if kind == 0:
            y, x = rng.integers(0, height), rng.integers(0, width)
            masks[i, y : y + rng.integers(1, height + 1), x : x + rng.integers(1, width + 1)] = True
        elif kind == 1:
            masks[i] = rng.random((height, width)) < rng.uniform(0.05, 0.9)
        elif kind == 2:
            masks[i, -rng.integers(1, height + 1) :, -rng.integers(1, width + 1) :] = True  # last pixel set
    return masks


def test_encode_and_decode_match_pycocotools_on_random_masks() -> None:
    rng = np.random.default_rng(0)
    for height, width in [(1, 1), (1, 7), (6, 1), (5, 9), (12, 4)]:
        for mask in _random_masks(rng, 40, height, width):
            crop = MaskCrop.from_full(mask)
            assert crop.area == int(mask.sum())
            np.testing.assert_array_equal(crop.full(), mask)
            counts = encode_mask(mask)
            assert encode_crop(crop) == counts
            # A crop that is not tight (here the whole frame) encodes to the same string.
            assert encode_crop(MaskCrop(mask, 0, 0, height, width)) == counts
            decoded = decode_rle(counts, height, width)
            np.testing.assert_array_equal(decoded.full(), mask)
            assert decoded.area == int(mask.sum()) and decoded.box == crop.box


def test_encode_and_decode_match_pycocotools_on_real_masks(kitti_mots_dir: Path) -> None:
    seq = read_mots_txt(kitti_mots_dir / "instances_txt" / "0002.txt")
    objects = [o for frame in sorted(seq.frames)[::40] for o in seq.frames[frame]]
    assert len(objects) > 20
    for obj in objects:
        full = obj.decode().astype(bool)
        crop = decode_rle(obj.rle_dict)
        assert crop.size == full.shape and crop.area == obj.area()
        np.testing.assert_array_equal(crop.full(), full)
        x, y, w, h = mask_utils.toBbox(obj.rle_dict).tolist()
        assert crop.box == (int(x), int(y), int(x + w), int(y + h))
        assert crop.crop.shape == (int(h), int(w))  # only the mask's box is built
        assert encode_crop(crop) == obj.rle


def test_crop_iou_and_disjoint_equal_the_frame_array_versions() -> None:
    rng = np.random.default_rng(1)
    for trial in range(30):
        a = _random_masks(rng, int(rng.integers(1, 6)), 9, 11)
        b = _random_masks(rng, int(rng.integers(1, 6)), 9, 11)
        np.testing.assert_array_equal(crop_iou(crops_from_masks(a), crops_from_masks(b)), mask_iou(a, b))
        scores = rng.integers(0, 3, len(b)).astype(np.float64)  # ties go to the lower index
        disjoint = make_disjoint_crops(crops_from_masks(b), scores)
        np.testing.assert_array_equal(np.stack([m.full() for m in disjoint]), make_disjoint(b, scores))


def test_make_disjoint_crops_leaves_its_inputs_alone() -> None:
    masks = np.zeros((2, 4, 6), bool)
    masks[0, :, :4] = True
    masks[1, :, 2:] = True
    crops = crops_from_masks(masks)
    out = make_disjoint_crops(crops, np.array([0.5, 0.9]))
    assert out[1] is crops[1] and out[0] is not crops[0]
    assert crops[0].area == 16 and out[0].area == 8 and out[0].box == (0, 0, 2, 4)


def test_frame_detections_from_crops_equal_from_arrays() -> None:
    rng = np.random.default_rng(2)
    masks = _random_masks(rng, 5, 7, 10)
    arrays = dict(boxes=np.zeros((5, 4)), labels=np.array([1, 2, 1, 2, 1]), scores=np.linspace(0.1, 0.9, 5), embeddings=np.ones((5, 3)))
    from_arrays = FrameDetections(masks=masks, **arrays)
    from_crops = FrameDetections(masks=crops_from_masks(masks), **arrays)
    for dets in (from_arrays, from_crops):
        assert (len(dets), dets.height, dets.width) == (5, 7, 10)
        np.testing.assert_array_equal(dets.masks, masks)
        assert dets.mask_areas().tolist() == masks.reshape(5, -1).sum(1).tolist()
        picked = dets.select(np.array([True, False, True, False, False]))
        np.testing.assert_array_equal(picked.masks, masks[[0, 2]])
        assert picked.labels.tolist() == [1, 1] and picked.height == 7
        assert dets.select(np.array([4, 1])).scores.tolist() == pytest.approx([0.9, 0.3])
    empty = FrameDetections(np.zeros((0, 4)), np.zeros(0), np.zeros(0), [], np.zeros((0, 3)), size=(7, 10))
    assert empty.masks.shape == (0, 7, 10)
    with pytest.raises(ValueError, match=r"needs size=\(H, W\)"):
        FrameDetections(np.zeros((0, 4)), np.zeros(0), np.zeros(0), [], np.zeros((0, 3)))
    with pytest.raises(ValueError, match="one frame size"):
        FrameDetections(masks=[MaskCrop.empty(7, 10)] * 4 + [MaskCrop.empty(8, 10)], **arrays)
    with pytest.raises(IndexError, match="out of range"):
        from_crops.select(np.array([5]))


def test_bad_crops_and_rle_strings_are_named() -> None:
    with pytest.raises(ValueError, match=r"crop 2 x 3 at \(x=4, y=0\) does not fit the 5 x 6 frame"):
        MaskCrop(np.ones((2, 3), bool), 4, 0, 5, 6)
    with pytest.raises(ValueError, match="not a COCO RLE counts string"):
        decode_rle("ab c", 4, 4)
    with pytest.raises(ValueError, match="sum to 5, expected 4 x 4 = 16"):
        decode_rle({"size": [4, 4], "counts": [2, 3]})


def test_compact_detections_round_trip_through_rle() -> None:
    rng = np.random.default_rng(3)
    masks = _random_masks(rng, 6, 8, 9)
    dets = FrameDetections(np.zeros((6, 4)), np.ones(6), np.linspace(0.2, 0.7, 6), masks, np.zeros((6, 2)))
    compact = CompactDetections.from_frame(dets, min_score=0.4)
    kept = np.linspace(0.2, 0.7, 6) >= 0.4
    reference = mask_utils.encode(np.asfortranarray(masks[kept].transpose(1, 2, 0).astype(np.uint8)))
    assert [r["counts"] for r in compact.rles] == [r["counts"] for r in reference]
    np.testing.assert_array_equal(compact.expand().masks, masks[kept])


def test_writers_and_overlay_from_crops_equal_the_frame_arrays() -> None:
    rng = np.random.default_rng(4)
    height, width = 40, 60
    masks = make_disjoint(_random_masks(rng, 6, height, width), np.arange(6.0))
    objects = [TrackedObject(i + 1, 1 + i % 2, 0.9, masks[i], np.array([2, 3, 30, 20], np.float32)) for i in range(6)]
    lines = tracked_to_mots(0, objects, height, width)
    assert [line.rle for line in lines] == [encode_mask(m) for m in masks]
    image = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    got = OverlayRenderer().render(image, objects)
    # The renderer as it drew frame-sized masks.
    expected = image.copy()
    for obj, mask in zip(objects, masks):
        colour = np.array(track_color(obj.track_id), np.float32)
        if mask.any():
            expected[mask] = (expected[mask].astype(np.float32) * 0.55 + colour * 0.45).astype(np.uint8)
            contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            cv2.drawContours(expected, contours, -1, tuple(int(c) for c in colour), 1)
    labelled = OverlayRenderer()
    for obj in objects:
        labelled._draw_label(expected, obj, max(0.35, min(height, width) / 900.0), 1)
    np.testing.assert_array_equal(got, expected)


class _MatrixKalman(KalmanFilter):
    """The filter written with the matrix products F and H (the reference for the sliced version)."""

    def process_noise(self, mean: np.ndarray) -> np.ndarray:
        a, h = mean[2], mean[3]
        p, v = self.std_weight_position * h, self.std_weight_velocity * h
        return np.diag(np.array([p, p, 0.5 * self.std_weight_aspect * a, p, v, v, 1e-5, v]) ** 2)

    def measurement_noise(self, mean: np.ndarray, score: float | None = None) -> np.ndarray:
        a, h = mean[2], mean[3]
        p = self.std_weight_position * h
        r = np.diag(np.array([p, p, self.std_weight_aspect * a, p]) ** 2)
        return (1.0 - float(score)) * r if self.nsa and score is not None else r

    def predict(self, mean: np.ndarray, covariance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.motion @ mean, self.motion @ covariance @ self.motion.T + self.process_noise(mean)

    def project(self, mean: np.ndarray, covariance: np.ndarray, score: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        return self.observation @ mean, self.observation @ covariance @ self.observation.T + self.measurement_noise(mean, score)

    def update(self, mean, covariance, measurement, score=None):  # type: ignore[no-untyped-def]
        projected, s = self.project(mean, covariance, score)
        gain = np.linalg.solve(s, (covariance @ self.observation.T).T).T
        return mean + gain @ (np.asarray(measurement, np.float64) - projected), covariance - gain @ s @ gain.T


@pytest.mark.parametrize("nsa", [False, True])
def test_kalman_equals_the_matrix_product_formulas_exactly(nsa: bool) -> None:
    rng = np.random.default_rng(5)
    fast, reference = KalmanFilter(nsa=nsa), _MatrixKalman(nsa=nsa)
    states = []
    for track in range(6):
        box = np.array([0, 0, 40, 90], np.float32) + rng.uniform(0, 300, 4).astype(np.float32)
        one = fast.initiate(xyxy_to_xyah(box))
        two = (one[0].copy(), one[1].copy())
        for step in range(12):
            one, two = fast.predict(*one), reference.predict(*two)
            noisy = box + rng.normal(0, 4, 4).astype(np.float32)
            z = xyxy_to_xyah(noisy)
            assert np.array_equal(z, xyxy_to_xyah(noisy[None])[0])  # one box: the scalar path
            score = float(rng.uniform(0.5, 0.99))
            assert np.array_equal(fast.gating_distance(*one, z[None]), reference.gating_distance(*two, z[None]))
            one, two = fast.update(*one, z, score), reference.update(*two, z, score)
            assert np.array_equal(one[0], two[0]) and np.array_equal(one[1], two[1])
        states.append(one)
    many = fast.predict_many(np.stack([m for m, _ in states]), np.stack([c for _, c in states]))
    for i, (mean, cov) in enumerate(states):
        one = reference.predict(mean, cov)
        assert np.array_equal(many[0][i], one[0]) and np.array_equal(many[1][i], one[1])
    measurements = xyxy_to_xyah(rng.uniform(0, 300, (5, 4)) + np.array([0, 0, 320, 320]))
    scores = rng.uniform(0.5, 0.99, 5).astype(np.float32)
    corrected = fast.update_many(many[0][:5], many[1][:5], measurements, scores)
    for i in range(5):
        one = reference.update(many[0][i], many[1][i], measurements[i], float(scores[i]))
        assert np.array_equal(corrected[0][i], one[0]) and np.array_equal(corrected[1][i], one[1])
    batched = fast.gating_distances(np.stack([m for m, _ in states]), np.stack([c for _, c in states]), measurements)
    assert np.array_equal(batched, np.stack([reference.gating_distance(m, c, measurements) for m, c in states]))


@pytest.mark.parametrize("protocol", [0, pickle.HIGHEST_PROTOCOL])
def test_detections_with_crops_pickle(protocol: int) -> None:
    # DetectionCollector is sent between DDP ranks with pickle (all_gather_object).
    masks = np.zeros((2, 5, 6), bool)
    masks[0, 1:3, 2:4] = True
    masks[1, 4, 5] = True
    dets = FrameDetections(np.zeros((2, 4)), np.array([1, 2]), np.array([0.5, 0.6]), masks, np.ones((2, 3)))
    back = pickle.loads(pickle.dumps(dets, protocol=protocol))
    np.testing.assert_array_equal(back.masks, masks)
    assert back.crops[0].box == (2, 1, 4, 3) and back.crops[1].area == 1 and (back.height, back.width) == (5, 6)


def test_overlapping_pairs_python_and_numpy_paths_agree() -> None:
    rng = np.random.default_rng(6)
    masks = crops_from_masks(_random_masks(rng, 40, 12, 15))  # 1600 pairs: the NumPy path
    wide = overlapping_pairs(masks, masks)
    tiny = [(i, j, *rest) for i in range(40) for (_, j, *rest) in overlapping_pairs([masks[i]], masks)]  # 40 pairs: Python
    assert wide == tiny and len(wide) > 100
    for i, j, x1, y1, x2, y2 in wide:
        a, b = masks[i].box, masks[j].box
        assert (x1, y1, x2, y2) == (max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3]))
