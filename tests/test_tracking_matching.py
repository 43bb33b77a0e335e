"""Matching functions: Hungarian assignment with gating, cascade, cost matrices."""

from __future__ import annotations

import numpy as np
import pytest

from segtrack.tracking import combined_cost, embedding_distance, linear_assignment, mask_boxes, mask_iou, matching_cascade


def test_linear_assignment_empty_inputs() -> None:
    assert linear_assignment(np.zeros((0, 0)), 1.0) == ([], [], [])
    assert linear_assignment(np.zeros((3, 0)), 1.0) == ([], [0, 1, 2], [])
    assert linear_assignment(np.zeros((0, 2)), 1.0) == ([], [], [0, 1])


def test_linear_assignment_optimal_and_max_cost_gating() -> None:
    cost = np.array([[0.1, 0.2], [0.15, 0.9]])
    # Greedy would take (0, 0) at 0.1 and leave (1, 1) at 0.9; the optimum is 0.2 + 0.15.
    assert linear_assignment(cost, 1.0) == ([(0, 1), (1, 0)], [], [])
    # With max_cost 0.5, (1, 1) is inadmissible anyway, still the same optimum.
    assert linear_assignment(cost, 0.5)[0] == [(0, 1), (1, 0)]
    # Above the threshold nothing matches.
    assert linear_assignment(np.array([[0.7, 0.8]]), 0.5) == ([], [0], [0, 1])
    # Exactly at max_cost is admissible.
    assert linear_assignment(np.array([[0.5]]), 0.5) == ([(0, 0)], [], [])


def test_linear_assignment_inf_entries_and_rectangular() -> None:
    cost = np.array([[np.inf, 0.3, np.inf], [np.inf, 0.2, 0.4]])
    matches, unmatched_rows, unmatched_cols = linear_assignment(cost, 1.0)
    assert matches == [(0, 1), (1, 2)]
    assert unmatched_rows == [] and unmatched_cols == [0]
    all_inf = np.full((2, 2), np.inf)
    assert linear_assignment(all_inf, 1.0) == ([], [0, 1], [0, 1])


def test_linear_assignment_rejects_bad_shape() -> None:
    with pytest.raises(ValueError, match="rows, cols"):
        linear_assignment(np.zeros(3), 1.0)


def test_embedding_distance_and_mask_iou_numbers() -> None:
    a = np.array([[0.0, 0.0], [3.0, 4.0]])
    b = np.array([[3.0, 4.0]])
    np.testing.assert_allclose(embedding_distance(a, b), [[5.0], [0.0]], atol=1e-9)
    assert embedding_distance(np.zeros((0, 2)), b).shape == (0, 1)
    m1 = np.zeros((1, 4, 4), bool)
    m1[0, :2, :2] = True  # 4 px
    m2 = np.zeros((2, 4, 4), bool)
    m2[0, :2, :] = True  # 8 px, overlap 4 -> IoU 4 / 8
    np.testing.assert_allclose(mask_iou(m1, m2), [[0.5, 0.0]])
    with pytest.raises(ValueError, match="image size"):
        mask_iou(m1, np.zeros((1, 5, 4), bool))


def test_combined_cost_normalisation_and_gating() -> None:
    appearance = np.array([[0.5, 1.5]])
    motion = np.array([[4.0, 1.0]])
    cost = combined_cost(appearance, 1.0, motion=motion, gating_threshold=8.0, motion_weight=0.5)
    # 0.5 * 4 / 8 + 0.5 * 0.5 = 0.5; the second pair is beyond the appearance gate.
    np.testing.assert_allclose(cost[0, 0], 0.5)
    assert np.isinf(cost[0, 1])
    gated_by_motion = combined_cost(np.array([[0.1]]), 1.0, motion=np.array([[9.0]]), gating_threshold=8.0, motion_weight=0.0)
    assert np.isinf(gated_by_motion[0, 0])
    with_iou = combined_cost(np.array([[0.4]]), 1.0, iou=np.array([[0.8]]), iou_weight=0.5)
    np.testing.assert_allclose(with_iou, [[0.5 * 0.4 + 0.5 * 0.2]])


def test_matching_cascade_prefers_recent_tracks_where_global_does_not() -> None:
    # Track 0 was seen last frame, track 1 two frames ago; one detection closer to track 1.
    cost = np.array([[0.6], [0.2]])

    def cost_fn(tracks, dets):
        return cost[np.ix_(tracks, dets)]

    matches, unmatched_tracks, unmatched_dets = matching_cascade(cost_fn, 1.0, [1, 2], [0, 1], [0])
    assert matches == [(0, 0)] and unmatched_tracks == [1] and unmatched_dets == []
    global_matches = linear_assignment(cost, 1.0)[0]
    assert global_matches == [(1, 0)]


def test_matching_cascade_lower_levels_take_leftovers() -> None:
    cost = np.array([[0.1, 0.9], [0.3, 0.2]])

    def cost_fn(tracks, dets):
        return cost[np.ix_(tracks, dets)]

    # Track 0 (level 1) takes det 0; track 1 (level 3) gets det 1.
    matches, unmatched_tracks, unmatched_dets = matching_cascade(cost_fn, 1.0, [1, 3], [0, 1], [0, 1])
    assert matches == [(0, 0), (1, 1)] and unmatched_tracks == [] and unmatched_dets == []
    assert matching_cascade(cost_fn, 1.0, [1, 3], [0, 1], []) == ([], [0, 1], [])


def test_mask_iou_crops_equal_brute_force() -> None:
    rng = np.random.default_rng(0)
    a = np.zeros((5, 16, 20), bool)
    b = np.zeros((6, 16, 20), bool)
    for masks in (a, b):
        for k in range(masks.shape[0] - 1):  # the last mask of each stays empty
            y, x = rng.integers(0, 10), rng.integers(0, 14)
            masks[k, y : y + 6, x : x + 6] = rng.random((6, 6)) < 0.8
    fa, fb = a.reshape(5, -1).astype(float), b.reshape(6, -1).astype(float)
    inter = fa @ fb.T
    union = fa.sum(1)[:, None] + fb.sum(1)[None] - inter
    expected = np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)
    assert (expected > 0).sum() >= 3  # the case has overlapping pairs
    np.testing.assert_allclose(mask_iou(a, b), expected)
    assert mask_boxes(a)[-1].tolist() == [0, 0, 0, 0]
