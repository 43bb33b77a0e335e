"""Tracker behaviour on small hand-made frames (24 x 32 px, 4-d embeddings)."""

from __future__ import annotations


import numpy as np
import pytest

from segtrack.data import CAR, PEDESTRIAN, read_mots_txt, write_mots_txt
from segtrack.tracking import FrameDetections, Tracker, TrackerConfig, tracked_to_mots
from segtrack.tracking.config import ClassTrackerConfig

H, W, D = 24, 32, 4


def det(label: int, box: tuple[int, int, int, int], emb: list[float], score: float = 0.99) -> dict:
    return {"label": label, "box": box, "emb": emb, "score": score}


def frame(*objects: dict) -> FrameDetections:
    """Rectangle masks filling each box (x1, y1, x2, y2 in pixels, x2/y2 exclusive)."""
    if not objects:
        return FrameDetections.empty(H, W, D)
    masks = np.zeros((len(objects), H, W), bool)
    for i, o in enumerate(objects):
        x1, y1, x2, y2 = o["box"]
        masks[i, y1:y2, x1:x2] = True
    return FrameDetections(
        boxes=np.array([o["box"] for o in objects], np.float32),
        labels=np.array([o["label"] for o in objects]),
        scores=np.array([o["score"] for o in objects], np.float32),
        masks=masks,
        embeddings=np.array([o["emb"] for o in objects], np.float32),
    )


def config(**overrides) -> TrackerConfig:
    classes = {
        CAR: ClassTrackerConfig(score_threshold=0.5, min_mask_area=4, max_embedding_distance=1.0, keep_alive=2),
        PEDESTRIAN: ClassTrackerConfig(score_threshold=0.5, min_mask_area=4, max_embedding_distance=1.0, keep_alive=3),
    }
    return TrackerConfig(classes=overrides.pop("classes", classes), **overrides)


A = [1.0, 0.0, 0.0, 0.0]
B = [0.0, 1.0, 0.0, 0.0]
C = [0.0, 0.0, 1.0, 0.0]


def ids(objects) -> dict[tuple[int, ...], int]:
    return {tuple(int(v) for v in o.box): o.track_id for o in objects}


def test_ids_stable_over_identical_frames() -> None:
    tracker = Tracker(config())
    f = frame(det(CAR, (1, 1, 8, 8), A), det(CAR, (12, 2, 20, 9), B), det(PEDESTRIAN, (24, 10, 28, 20), C))
    first = tracker.update(f)
    assert sorted(o.track_id for o in first) == [1, 2, 3]
    for _ in range(5):
        assert ids(tracker.update(f)) == ids(first)
    assert len(tracker.tracks) == 3


@pytest.mark.parametrize("gap, same_id", [(1, True), (2, True), (3, False)])
def test_vanish_keep_alive(gap: int, same_id: bool) -> None:
    # Car keep_alive = 2: a gap of up to 2 frames keeps the id, a gap of 3 starts a new track.
    tracker = Tracker(config())
    f = frame(det(CAR, (1, 1, 8, 8), A))
    (first,) = tracker.update(f)
    for _ in range(gap):
        assert tracker.update(frame()) == []
    (again,) = tracker.update(f)
    assert (again.track_id == first.track_id) is same_id
    if not same_id:
        assert again.track_id == 2


def test_pedestrian_keep_alive_is_per_class() -> None:
    tracker = Tracker(config())
    f = frame(det(CAR, (1, 1, 8, 8), A), det(PEDESTRIAN, (24, 10, 28, 20), C))
    before = {o.class_id: o.track_id for o in tracker.update(f)}
    for _ in range(3):  # beyond the car's keep_alive (2), within the pedestrian's (3)
        tracker.update(frame())
    after = {o.class_id: o.track_id for o in tracker.update(f)}
    assert after[PEDESTRIAN] == before[PEDESTRIAN]
    assert after[CAR] not in before.values()


def test_crossing_objects_keep_ids_when_vectors_differ() -> None:
    tracker = Tracker(config())
    seen: dict[str, set[int]] = {"A": set(), "B": set()}
    for t in range(9):
        xa, xb = 2 + 3 * t, 26 - 3 * t  # A moves right, B left; they swap sides at t = 4
        dets = [det(CAR, (xa, 5, xa + 5, 12), A), det(CAR, (xb, 8, xb + 5, 15), B, score=0.9)]
        objects = tracker.update(frame(*dets))
        by_y = {int(o.box[1]): o.track_id for o in objects}  # A lies at y = 5, B at y = 8
        seen["A"].add(by_y[5])
        seen["B"].add(by_y[8])
    assert seen == {"A": {1}, "B": {2}}


def test_max_embedding_distance_gates_matches() -> None:
    tracker = Tracker(config())
    (first,) = tracker.update(frame(det(CAR, (1, 1, 8, 8), A)))
    # Distance sqrt(2) > 1.0: a new track, although the mask is identical.
    (second,) = tracker.update(frame(det(CAR, (1, 1, 8, 8), B)))
    assert second.track_id != first.track_id
    # Distance 0.5 <= 1.0: continues.
    (third,) = tracker.update(frame(det(CAR, (1, 1, 8, 8), [0.0, 1.0, 0.5, 0.0])))
    assert third.track_id == second.track_id


def test_classes_never_match_each_other_and_ids_unique_across_classes() -> None:
    tracker = Tracker(config())
    out1 = tracker.update(frame(det(CAR, (1, 1, 8, 8), A)))
    out2 = tracker.update(frame(det(PEDESTRIAN, (1, 1, 8, 8), A)))
    assert out1[0].track_id == 1 and out2[0].track_id == 2 and out2[0].class_id == PEDESTRIAN
    out3 = tracker.update(frame(det(CAR, (1, 1, 8, 8), A), det(PEDESTRIAN, (20, 1, 28, 8), A)))
    assert {o.track_id for o in out3} == {1, 2}


def test_empty_frames_are_fine() -> None:
    tracker = Tracker(config())
    assert tracker.update(frame()) == []
    assert tracker.update(frame()) == []
    out = tracker.update(frame(det(CAR, (1, 1, 8, 8), A)))
    assert [o.track_id for o in out] == [1]
    assert tracker.update(frame()) == []


def test_score_and_area_thresholds_drop_detections() -> None:
    tracker = Tracker(config())
    out = tracker.update(frame(det(CAR, (1, 1, 8, 8), A, score=0.4), det(CAR, (20, 1, 21, 3), B)))  # 2 px < 4
    assert out == [] and tracker.tracks == []


def low_score_config(low: float, **overrides) -> TrackerConfig:
    classes = {CAR: ClassTrackerConfig(score_threshold=0.8, min_mask_area=4, keep_alive=2, low_score_threshold=low)}
    return config(classes=classes, **overrides)


def test_low_score_detections_continue_tracks_but_never_start_them() -> None:
    # ByteTrack's second association: a car fading into an occlusion scores 0.6 (below 0.8).
    seen = frame(det(CAR, (2, 2, 10, 8), A))
    fading = frame(det(CAR, (3, 2, 10, 8), A, score=0.6), det(CAR, (20, 10, 28, 16), B, score=0.6))
    off, on = Tracker(low_score_config(1.0)), Tracker(low_score_config(0.5))
    for tracker in (off, on):
        (first,) = tracker.update(seen)
        assert first.track_id == 1
    assert off.update(fading) == []  # off: the low-scoring detections are dropped
    out = on.update(fading)
    assert [(o.track_id, tuple(int(v) for v in o.box)) for o in out] == [(1, (3, 2, 10, 8))]  # the new car stays out
    assert [t.track_id for t in on.tracks] == [1]
    assert out[0].score == pytest.approx(0.6)
    # below low_score_threshold: dropped as before
    assert on.update(frame(det(CAR, (3, 2, 10, 8), A, score=0.4))) == []


def test_low_score_association_needs_mask_overlap_and_a_recent_track() -> None:
    far = frame(det(CAR, (20, 10, 28, 16), A, score=0.6))  # same vector, no overlap with the track
    tracker = Tracker(low_score_config(0.5))
    tracker.update(frame(det(CAR, (2, 2, 10, 8), A)))
    assert tracker.update(far) == []
    # a track missed in the previous frame is not continued by a low-scoring detection
    tracker = Tracker(low_score_config(0.5))
    tracker.update(frame(det(CAR, (2, 2, 10, 8), A)))
    tracker.update(frame())
    assert tracker.update(frame(det(CAR, (2, 2, 10, 8), A, score=0.6))) == []
    (again,) = tracker.update(frame(det(CAR, (2, 2, 10, 8), A)))  # a confident detection still does
    assert again.track_id == 1
    # the IoU gate is the global low_score_min_iou: 0 lets the far detection through
    tracker = Tracker(low_score_config(0.5, low_score_min_iou=0.0))
    tracker.update(frame(det(CAR, (2, 2, 10, 8), A)))
    assert [o.track_id for o in tracker.update(far)] == [1]


def test_n_init_confirms_after_consecutive_hits() -> None:
    tracker = Tracker(config(n_init=3))
    f = frame(det(CAR, (1, 1, 8, 8), A))
    assert tracker.update(f) == []
    assert tracker.update(f) == []
    (obj,) = tracker.update(f)
    assert obj.track_id == 1
    # A tentative track that misses one frame is deleted; its id is not reused.
    tracker.update(frame(det(CAR, (20, 1, 28, 8), B)))
    tracker.update(frame(det(CAR, (1, 1, 8, 8), A)))
    assert [t.track_id for t in tracker.tracks if not t.is_confirmed] == []
    assert tracker.update(f)[0].track_id == 1
    tracker.update(frame(det(CAR, (1, 1, 8, 8), A), det(CAR, (20, 1, 28, 8), B)))
    tentative = [t.track_id for t in tracker.tracks if t.is_tentative]
    assert tentative == [3]  # id 2 went to the deleted tentative track of B


def test_n_init_one_outputs_new_detections_at_once() -> None:
    out = Tracker(config(n_init=1)).update(frame(det(CAR, (1, 1, 8, 8), A)))
    assert len(out) == 1


def _cascade_scenario(matching: str) -> int:
    """Track 1 (emb A) is seen every frame; track 2 (emb A') misses frame 2. In frame 3 one
    detection lies closer to track 2 in embedding space. Returns the id it receives."""
    a_prime = [0.6, 0.6, 0.0, 0.0]
    tracker = Tracker(config(matching=matching))
    tracker.update(frame(det(CAR, (1, 1, 8, 8), A), det(CAR, (20, 1, 28, 8), a_prime)))
    tracker.update(frame(det(CAR, (1, 1, 8, 8), A)))
    # Distances: to track 1 (A) 0.5, to track 2 (A') ~0.22.
    out = tracker.update(frame(det(CAR, (10, 1, 17, 8), [0.55, 0.45, 0.0, 0.0])))
    return out[0].track_id


def test_cascade_and_global_differ_as_specified() -> None:
    assert _cascade_scenario("global") == 2  # lowest total cost
    assert _cascade_scenario("cascade") == 1  # the track seen in the last frame chooses first


def test_mask_iou_term_outweighs_a_small_appearance_difference() -> None:
    # The detection's vector is closer to track 1 (0.1 vs 0.2), its mask overlaps track 2's
    # last mask (IoU 49 / 63). Appearance alone picks track 1; with weight 0.5 the costs are
    # 0.5 * 0.1 + 0.5 * 1 = 0.55 against 0.5 * 0.2 + 0.5 * (1 - 0.78) = 0.21: track 2.
    for weight, expected in ((0.0, 1), (0.5, 2)):
        tracker = Tracker(config(mask_iou_weight=weight))
        tracker.update(frame(det(CAR, (1, 1, 8, 8), A), det(CAR, (20, 1, 28, 8), [0.7, 0.0, 0.0, 0.0])))
        (obj,) = tracker.update(frame(det(CAR, (21, 1, 29, 8), [0.9, 0.0, 0.0, 0.0])))
        assert obj.track_id == expected


def test_kalman_gating_rejects_implausible_jumps() -> None:
    cfg = config(kalman=True, motion_weight=0.5)
    tracker = Tracker(cfg)
    for t in range(4):
        tracker.update(frame(det(CAR, (1 + t, 1, 8 + t, 8), A)))
    (near,) = tracker.update(frame(det(CAR, (5, 1, 12, 8), A)))
    assert near.track_id == 1
    (far,) = tracker.update(frame(det(CAR, (24, 14, 31, 21), A)))  # jumps ~20 px: gated
    assert far.track_id == 2
    # Without the filter the same jump keeps the id (appearance only).
    plain = Tracker(config())
    for t in range(5):
        plain.update(frame(det(CAR, (1 + t, 1, 8 + t, 8), A)))
    assert plain.update(frame(det(CAR, (24, 14, 31, 21), A)))[0].track_id == 1


def test_ema_embedding_update() -> None:
    tracker = Tracker(config(embedding_update="ema", ema_momentum=0.75))
    tracker.update(frame(det(CAR, (1, 1, 8, 8), A)))
    tracker.update(frame(det(CAR, (1, 1, 8, 8), [0.6, 0.8, 0.0, 0.0])))
    assert len(tracker.tracks) == 1
    np.testing.assert_allclose(tracker.tracks[0].embedding, [0.9, 0.2, 0.0, 0.0], rtol=1e-6)
    last = Tracker(config())
    last.update(frame(det(CAR, (1, 1, 8, 8), A)))
    last.update(frame(det(CAR, (1, 1, 8, 8), [0.5, 0.5, 0.0, 0.0])))
    np.testing.assert_allclose(last.tracks[0].embedding, [0.5, 0.5, 0.0, 0.0])


def test_output_masks_disjoint_by_score() -> None:
    tracker = Tracker(config())
    out = tracker.update(frame(det(CAR, (0, 0, 10, 10), A, score=0.7), det(PEDESTRIAN, (5, 5, 12, 20), B, score=0.95)))
    by_class = {o.class_id: o for o in out}
    union = np.zeros((H, W), int)
    for o in out:
        union += o.mask
    assert union.max() == 1
    assert by_class[PEDESTRIAN].mask.sum() == 7 * 15  # the higher score keeps all its pixels
    assert by_class[CAR].mask.sum() == 100 - 5 * 5


def test_output_masks_disjoint_by_nearest_box_bottom() -> None:
    # a far car (box ends at y=10, higher score) overlapped by a near car lower in the frame
    far, near = det(CAR, (0, 0, 12, 10), A, score=0.99), det(CAR, (6, 4, 20, 16), B, score=0.6)
    by_score = {tuple(int(v) for v in o.box): o.mask.sum() for o in Tracker(config()).update(frame(far, near))}
    nearest = Tracker(config(overlap_priority="nearest")).update(frame(far, near))
    by_depth = {tuple(int(v) for v in o.box): o.mask.sum() for o in nearest}
    assert by_score == {(0, 0, 12, 10): 120, (6, 4, 20, 16): 14 * 12 - 6 * 6}
    assert by_depth == {(0, 0, 12, 10): 120 - 6 * 6, (6, 4, 20, 16): 14 * 12}  # the lower box keeps its pixels
    with pytest.raises(ValueError, match="overlap_priority: expected one of \\['score', 'nearest'\\]"):
        config(overlap_priority="depth")


def test_object_swallowed_by_overlap_is_not_output() -> None:
    tracker = Tracker(config())
    out = tracker.update(frame(det(CAR, (0, 0, 10, 10), A, score=0.99), det(CAR, (2, 2, 5, 5), B, score=0.6)))
    assert [o.track_id for o in out] == [1]
    assert len(tracker.tracks) == 2  # the hidden detection still has a track


def test_ids_skip_10000_and_reset_restarts() -> None:
    tracker = Tracker(config())
    tracker._next_id = 9999
    out = tracker.update(frame(det(CAR, (1, 1, 8, 8), A), det(CAR, (20, 1, 28, 8), B)))
    assert sorted(o.track_id for o in out) == [9999, 10001]
    tracker.reset()
    assert tracker.update(frame(det(CAR, (1, 1, 8, 8), A)))[0].track_id == 1


def test_bad_frames_raise_clear_errors() -> None:
    tracker = Tracker(config())
    tracker.update(frame(det(CAR, (1, 1, 8, 8), A)))
    with pytest.raises(ValueError, match="size"):
        tracker.update(FrameDetections.empty(H + 1, W, D))
    with pytest.raises(ValueError, match="5-d embeddings"):
        f = frame(det(CAR, (1, 1, 8, 8), A))
        tracker.update(FrameDetections(f.boxes, f.labels, f.scores, f.crops, np.zeros((1, 5), np.float32)))
    with pytest.raises(TypeError, match="FrameDetections"):
        tracker.update({"boxes": []})


def test_tracked_to_mots_round_trip(tmp_path) -> None:
    tracker = Tracker(config())
    lines = []
    f = frame(det(CAR, (1, 1, 8, 8), A), det(PEDESTRIAN, (20, 4, 26, 20), B))
    for t in range(3):
        lines += tracked_to_mots(t, tracker.update(f), H, W)
    path = tmp_path / "0000.txt"
    write_mots_txt(path, lines)
    seq = read_mots_txt(path)
    assert sorted(seq.frames) == [0, 1, 2]
    assert seq.track_ids(CAR) == {1} and seq.track_ids(PEDESTRIAN) == {2}
    assert seq.frames[0][0].area() == 49
