"""The inference shortcuts of the RoI heads change no number.

- The box head runs on the final boxes a second time only where its output is read (C4's conv5
  map feeds the mask head; `association_source: roi` reads the RoI vectors).
- In eval, a window with more RoIs than `eval_box_chunk` (`EVAL_BOX_CHUNK`) runs the box head frame by frame: the
  same detections as one pass.
"""

from __future__ import annotations

import pytest
import torch

import segtrack.models.roi_heads as roi_heads
from segtrack.models import TINY, build_model


def _net(**changes: object) -> torch.nn.Module:
    torch.manual_seed(0)
    net = build_model(TINY.replace(**changes)).eval()
    net.fix_workload(12, 6)
    return net


@pytest.mark.parametrize(
    ("layout", "source", "passes"),
    [("fpn", "mask", 1), ("fpn", "roi", 2), ("c4", "mask", 2), ("c4", "roi", 2)],
)
def test_box_head_passes_in_eval(layout: str, source: str, passes: int) -> None:
    net = _net(layout=layout, association_source=source)
    calls: list[int] = []
    net.roi_heads.box_head.register_forward_hook(lambda m, i, o: calls.append(int(i[0].shape[0])) and None)
    with torch.inference_mode():
        _, dets = net(torch.rand(2, 3, 64, 96))
    assert [d["boxes"].shape[0] for d in dets] == [6, 6]
    assert calls == [24, 12][:passes]  # proposals of both frames, then (if at all) their detections


@pytest.mark.parametrize("layout", ["c4", "fpn"])
def test_box_head_frame_by_frame_gives_the_same_detections(layout: str) -> None:
    net = _net(layout=layout, temporal="conv3d", association_source="roi")
    images = torch.rand(3, 3, 64, 96)
    calls: list[int] = []
    net.roi_heads.box_head.register_forward_hook(lambda m, i, o: calls.append(int(i[0].shape[0])) and None)
    with torch.inference_mode():
        _, whole = net(images)
        assert calls == [36, 18]
        assert net.roi_heads.eval_box_chunk == roi_heads.EVAL_BOX_CHUNK > 36
        net.roi_heads.eval_box_chunk = 10
        calls.clear()
        _, framewise = net(images)
    assert calls == [12, 12, 12, 6, 6, 6]
    for a, b in zip(whole, framewise):
        assert a.keys() == b.keys()
        for key in a:
            torch.testing.assert_close(a[key], b[key], rtol=1e-5, atol=1e-6)
