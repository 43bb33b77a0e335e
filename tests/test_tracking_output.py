"""FrameDetections construction and output helpers (disjoint masks, MOTS conversion)."""

from __future__ import annotations

import numpy as np
import pytest

from segtrack.data import CAR, PEDESTRIAN
from segtrack.tracking import FrameDetections, TrackedObject, make_disjoint, tracked_to_mots


def test_from_network_accepts_probabilities_n1hw() -> None:
    probs = np.zeros((2, 1, 4, 5), np.float32)
    probs[0, 0, :2, :2] = 0.9
    probs[1, 0, 2:, 3:] = 0.5  # exactly the threshold: not foreground (mask > threshold)
    probs[1, 0, 3, 4] = 0.51
    dets = FrameDetections.from_network(
        {
            "boxes": np.zeros((2, 4)),
            "labels": np.array([1, 2]),
            "scores": np.array([0.9, 0.8]),
            "masks": probs,
            "embeddings": np.ones((2, 3)),
        }
    )
    assert (dets.height, dets.width, dets.embedding_dim, len(dets)) == (4, 5, 3, 2)
    assert dets.masks.dtype == bool and dets.labels.dtype == np.int64
    assert dets.mask_areas().tolist() == [4, 1]


def test_from_network_nhw_and_empty() -> None:
    dets = FrameDetections.from_network(
        {"boxes": np.zeros((0, 4)), "labels": np.zeros(0), "scores": np.zeros(0), "masks": np.zeros((0, 6, 7)), "embeddings": np.zeros((0, 8))}
    )
    assert len(dets) == 0 and (dets.height, dets.width) == (6, 7)
    empty = FrameDetections.empty(3, 4, 16)
    assert empty.masks.shape == (0, 3, 4) and empty.embeddings.shape == (0, 16)


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("boxes", np.zeros((2, 3)), "boxes must be"),
        ("labels", np.zeros(3), "labels must be"),
        ("scores", np.array([0.5, 1.5]), r"scores must lie in \[0, 1\]"),
        ("embeddings", np.zeros((1, 4)), "embeddings must be"),
        ("masks", np.zeros((2, 4)), r"masks must be \[N, H, W\]"),
    ],
)
def test_detections_reject_bad_shapes(field: str, value: np.ndarray, message: str) -> None:
    arrays = {
        "boxes": np.zeros((2, 4)),
        "labels": np.array([1, 2]),
        "scores": np.array([0.5, 0.6]),
        "masks": np.zeros((2, 4, 5), bool),
        "embeddings": np.zeros((2, 4)),
    }
    arrays[field] = value
    with pytest.raises(ValueError, match=message):
        FrameDetections(**arrays)


def test_from_network_missing_key() -> None:
    with pytest.raises(ValueError, match="lacks"):
        FrameDetections.from_network({"boxes": np.zeros((0, 4))})


def test_make_disjoint_gives_overlap_to_higher_score() -> None:
    masks = np.zeros((3, 4, 4), bool)
    masks[0, :, :2] = True
    masks[1, :, 1:3] = True
    masks[2, 0, :] = True
    out = make_disjoint(masks, np.array([0.5, 0.9, 0.7]))
    assert out.sum(0).max() == 1
    assert out[1].sum() == 8  # highest score keeps everything
    assert out[2].sum() == 2  # row 0 minus columns 1, 2
    assert out[0].sum() == 3  # column 0 minus row 0


def test_tracked_to_mots_checks_inputs() -> None:
    m1 = np.zeros((4, 5), bool)
    m1[0, 0] = True
    m2 = np.zeros((4, 5), bool)
    m2[3, 4] = True
    objs = [TrackedObject(3, CAR, 0.9, m1, np.zeros(4, np.float32)), TrackedObject(7, PEDESTRIAN, 0.8, m2, np.zeros(4, np.float32))]
    lines = tracked_to_mots(5, objs, 4, 5)
    assert [(o.frame, o.obj_id, o.class_id, o.area()) for o in lines] == [(5, 3, CAR, 1), (5, 7, PEDESTRIAN, 1)]
    with pytest.raises(ValueError, match="overlaps"):
        tracked_to_mots(0, [objs[0], TrackedObject(4, CAR, 0.5, m1, np.zeros(4))], 4, 5)
    with pytest.raises(ValueError, match="twice"):
        tracked_to_mots(0, [objs[0], TrackedObject(3, CAR, 0.5, m2, np.zeros(4))], 4, 5)
    with pytest.raises(ValueError, match="shape"):
        tracked_to_mots(0, objs, 5, 5)
    with pytest.raises(ValueError, match="10000"):
        tracked_to_mots(0, [TrackedObject(10000, CAR, 0.5, m1, np.zeros(4))], 4, 5)
