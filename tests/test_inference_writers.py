"""Writers (txt, PNG, overlay video)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from segtrack.data import read_mots_txt
from segtrack.inference.writers import (
    MotsTxtWriter,
    OverlayRenderer,
    PngInstanceWriter,
    instance_map,
    track_color,
    write_overlay_video,
)
from segtrack.tracking import TrackedObject

H, W = 40, 60


def obj(track_id: int, class_id: int, y0: int, y1: int, x0: int, x1: int, score: float = 0.9) -> TrackedObject:
    mask = np.zeros((H, W), bool)
    mask[y0:y1, x0:x1] = True
    return TrackedObject(track_id, class_id, score, mask, np.array([x0, y0, x1, y1], np.float32))


def test_txt_round_trips_through_the_data_layer(tmp_path: Path) -> None:
    frames = {0: [obj(1, 1, 5, 15, 5, 20), obj(2, 2, 20, 35, 30, 40)], 1: [], 3: [obj(1, 1, 6, 16, 7, 22)]}
    with MotsTxtWriter(tmp_path / "0000.txt") as writer:
        for f, objects in frames.items():
            writer.write_frame(f, objects, H, W)
    assert writer.lines == 3
    seq = read_mots_txt(tmp_path / "0000.txt", validate=True)
    assert sorted(seq.frames) == [0, 3]
    got = {(o.frame, o.obj_id, o.class_id): o.decode() for o in seq.objects()}
    assert set(got) == {(0, 1, 1), (0, 2, 2), (3, 1, 1)}
    np.testing.assert_array_equal(got[(0, 2, 2)].astype(bool), frames[0][1].mask)
    np.testing.assert_array_equal(got[(3, 1, 1)].astype(bool), frames[3][0].mask)


def test_txt_writer_rejects_overlaps_and_wrong_sizes(tmp_path: Path) -> None:
    with MotsTxtWriter(tmp_path / "x.txt") as writer:
        with pytest.raises(ValueError, match="overlap"):
            writer.write_frame(0, [obj(1, 1, 0, 10, 0, 10), obj(2, 1, 5, 15, 5, 15)], H, W)
        with pytest.raises(ValueError, match="mask shape"):
            writer.write_frame(0, [obj(1, 1, 0, 10, 0, 10)], H + 1, W)


def test_png_instance_maps(tmp_path: Path) -> None:
    writer = PngInstanceWriter(tmp_path / "instances" / "0000")
    path = writer.write_frame(12, [obj(3, 1, 0, 10, 0, 10), obj(7, 2, 20, 30, 20, 30)], H, W)
    assert path.name == "000012.png"
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert img.dtype == np.uint16 and img.shape == (H, W)
    assert img[5, 5] == 1003 and img[25, 25] == 2007 and img[35, 50] == 0
    assert sorted(np.unique(img).tolist()) == [0, 1003, 2007]
    with pytest.raises(ValueError, match="does not fit the PNG"):
        instance_map([obj(1000, 1, 0, 5, 0, 5)], H, W)


def test_track_colours_are_stable_and_distinct() -> None:
    colours = [track_color(i) for i in range(1, 21)]
    assert colours == [track_color(i) for i in range(1, 21)]
    assert len(set(colours)) == 20
    # neighbouring ids differ clearly
    for a, b in zip(colours, colours[1:]):
        assert sum(abs(x - y) for x, y in zip(a, b)) > 60


def test_overlay_tints_masks_labels_and_trajectories() -> None:
    image = np.full((H, W, 3), 100, np.uint8)
    renderer = OverlayRenderer(alpha=0.5, trajectories=True)
    first = renderer.render(image, [obj(1, 1, 20, 30, 5, 15)])
    colour = np.array(track_color(1), np.float32)
    expected = (100 * 0.5 + colour * 0.5).astype(np.uint8)
    np.testing.assert_array_equal(first[26, 10], expected)  # inside the mask, away from label/contour
    np.testing.assert_array_equal(first[35, 50], [100, 100, 100])  # far from everything
    np.testing.assert_array_equal(image[26, 10], [100, 100, 100])  # input untouched
    second = renderer.render(image, [obj(1, 1, 20, 30, 40, 50)])
    # the trajectory joins the box centres (10, 25) and (45, 25): pixels between are coloured
    assert renderer.active_trails == 1
    assert not np.array_equal(second[25, 28], [100, 100, 100])
    plain = OverlayRenderer(trajectories=False).render(image, [obj(1, 1, 20, 30, 40, 50)])
    np.testing.assert_array_equal(plain[25, 28], [100, 100, 100])


def test_write_overlay_video(tmp_path: Path) -> None:
    frames = (np.full((H, W, 3), 30 * i, np.uint8) for i in range(5))
    tracked = ([obj(1, 1, 5, 15, 5 + 5 * i, 20 + 5 * i)] for i in range(5))
    path = tmp_path / "out" / "demo.mp4"
    assert write_overlay_video(frames, tracked, path, fps=5.0, trajectories=True) == 5
    cap = cv2.VideoCapture(str(path))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 5
    ok, first = cap.read()
    assert ok and first.shape == (H, W, 3)
    cap.release()
    assert sorted(p.name for p in path.parent.iterdir()) == ["demo.mp4"]


def test_write_overlay_video_length_mismatch_leaves_nothing(tmp_path: Path) -> None:
    frames = [np.zeros((H, W, 3), np.uint8)] * 3
    with pytest.raises(ValueError, match="more entries"):
        write_overlay_video(frames, [[], [], [], []], tmp_path / "v.mp4", fps=5.0)
    with pytest.raises(ValueError, match="ended after 2"):
        write_overlay_video(frames, [[], []], tmp_path / "v.mp4", fps=5.0)
    with pytest.raises(ValueError, match="no frames"):
        write_overlay_video([], [], tmp_path / "v.mp4", fps=5.0)
    assert list(tmp_path.iterdir()) == []
