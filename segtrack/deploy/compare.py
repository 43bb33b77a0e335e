"""How far an exported network's detections lie from the eager network's (the export checks).

One function for both export formats (``segtrack.deploy.export`` for the TorchScript file,
``segtrack.deploy.exported_program`` for the ``.pt2``); each caller turns a mismatch into its own
error class.
"""

from __future__ import annotations

from typing import Dict, List, Tuple

import torch
from torch import Tensor

COMPARED_KEYS = ("boxes", "scores", "masks", "embeddings")


class DetectionMismatch(RuntimeError):
    """The two networks found different frames, detection counts or labels (``str`` says where)."""


def compare_detections(want: List[Dict[str, Tensor]], got: List[Dict[str, Tensor]], exported: str = "the exported module") -> Tuple[float, int]:
    """``(largest |difference| over boxes/scores/masks/embeddings, detections)`` between the eager
    network's per-frame outputs ``want`` and an export's ``got`` (named ``exported`` in messages).

    Raises :class:`DetectionMismatch` when the frame counts, a frame's detection count or its
    labels differ: then no value-wise difference means anything.
    """
    if len(want) != len(got):
        raise DetectionMismatch(f"{exported} returned {len(got)} frames of detections; expected {len(want)}")
    worst, count = 0.0, 0
    for i, (a, b) in enumerate(zip(want, got)):
        if a["boxes"].shape[0] != b["boxes"].shape[0] or not torch.equal(a["labels"].cpu(), b["labels"].cpu()):
            raise DetectionMismatch(
                f"frame {i}: eager network found {a['boxes'].shape[0]} detections (labels {a['labels'].tolist()}), "
                f"{exported} {b['boxes'].shape[0]} (labels {b['labels'].tolist()})"
            )
        count += int(a["boxes"].shape[0])
        for key in COMPARED_KEYS:
            if a[key].numel():
                worst = max(worst, float((a[key].double().cpu() - b[key].double().cpu()).abs().max()))
    return worst, count
