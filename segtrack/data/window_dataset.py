"""Sliding windows of ``T`` consecutive frames with per-frame detection targets.

``ds[i] -> (images, targets, info)``:

- ``images``: ``FloatTensor[T, 3, H, W]``, RGB in ``[0, 1]`` (every frame of a window has one size).
- ``targets``: one dict per frame, torchvision detection form::

      boxes       Float[N, 4]   x1, y1, x2, y2 in pixel-edge coordinates (COCO x + w), from the masks
      labels      Int64[N]      1 car, 2 pedestrian (never the ignore class)
      masks       UInt8[N, H, W] 0/1
      track_ids   Int64[N]      the annotation's object id (class * 1000 + instance)
      ignore_mask UInt8[H, W]   union of the frame's ignore regions (class 10)

- ``info``: ``{"sequence": str, "frames": list[int]}`` (0-based KITTI frame numbers).

Windows start every ``stride`` frames. The last partial window: when the frames after the last
regular start are not covered, one more window is added, shifted to end at the sequence's last
frame (it overlaps the previous one); a sequence shorter than ``window`` gives one window of all
its frames (``T`` < ``window``). ``drop_last_partial=True`` instead skips both, so every window
has exactly ``window`` frames and starts on the stride grid.

Annotations are parsed and validated once per sequence at construction (errors surface before
training starts); masks are decoded from RLE only for the frames of the requested window.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Sequence, TypedDict

import cv2
import numpy as np
import torch
from pycocotools import mask as mask_utils

from segtrack.data.augment import (
    IDENTITY,
    AugmentParams,
    WindowAugment,
    augment_frame,
    boxes_from_masks,
    photometric_lut,
    scaled_size,
)
from segtrack.data.coco_rle import decode_rles
from segtrack.data.dataset_index import MotsDatasetIndex
from segtrack.data.errors import DatasetLayoutError, MotsFormatError
from segtrack.data.mots_objects import IGNORE, MotsObject
from segtrack.data.seqmap import SeqmapEntry

Target = dict[str, torch.Tensor]


class WindowInfo(TypedDict):
    """Where a window comes from: its sequence and 0-based frame numbers."""

    sequence: str
    frames: list[int]


Window = tuple[torch.Tensor, list[Target], WindowInfo]


@dataclass(frozen=True)
class WindowSpec:
    """One window: ``frames`` of ``sequence`` (consecutive, 0-based)."""

    sequence: str
    frames: tuple[int, ...]


def window_starts(first: int, last: int, window: int, stride: int, drop_last_partial: bool) -> list[tuple[int, int]]:
    """``(start, length)`` of the windows over frames ``first..last`` (see the module docstring)."""
    n = last - first + 1
    if n <= 0:
        return []
    if n < window:
        return [] if drop_last_partial else [(first, n)]
    starts = list(range(first, last - window + 2, stride))
    if not drop_last_partial and starts[-1] + window - 1 < last:
        starts.append(last - window + 1)
    return [(s, window) for s in starts]


class MotsWindowDataset(torch.utils.data.Dataset):
    """Windows over a KITTI-MOTS-layout dataset (``root/image_02``, ``root/instances_txt``).

    - ``seqmap``: seqmap file or entries (``None``: every annotated sequence).
    - ``window``, ``stride``: frames per window and distance between window starts.
    - ``augment``: a :class:`WindowAugment`, drawn once per window (``None``: no augmentation).
    - ``scale``: fixed resize factor applied to every frame (before augmentation's scale).
    - ``max_size``: if set, frames are shrunk further so the longer side is at most this.
    - ``index``: an existing :class:`MotsDatasetIndex` to reuse (then ``root``/``seqmap`` only name it).

    Raises :class:`DatasetLayoutError` (naming ``image_02/<seq>/<frame:06d>.png``) when a
    sequence's images are missing, and :class:`MotsFormatError` for bad annotations, or an image
    whose size differs from its annotations or from the sequence's other frames.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        seqmap: str | os.PathLike | Sequence[SeqmapEntry] | None = None,
        window: int = 8,
        stride: int = 1,
        augment: WindowAugment | None = None,
        drop_last_partial: bool = False,
        scale: float = 1.0,
        max_size: int | None = None,
        index: MotsDatasetIndex | None = None,
    ) -> None:
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        if stride < 1:
            raise ValueError(f"stride must be >= 1, got {stride}")
        if not scale > 0:
            raise ValueError(f"scale must be > 0, got {scale}")
        if max_size is not None and max_size < 1:
            raise ValueError(f"max_size must be >= 1 or None, got {max_size}")
        self.index = index if index is not None else MotsDatasetIndex(root, seqmap)
        self.window = window
        self.stride = stride
        self.augment = augment
        self.drop_last_partial = drop_last_partial
        self.scale = float(scale)
        self.max_size = max_size
        self.index.check_images()
        self.windows: list[WindowSpec] = []
        self._sizes: dict[str, tuple[int, int] | None] = {}
        for name in self.index.sequences:
            self._sizes[name] = self.index.annotations(name).image_size  # parses + validates
            first, last = self.index.frame_range(name)
            for start, length in window_starts(first, last, window, stride, drop_last_partial):
                self.windows.append(WindowSpec(name, tuple(range(start, start + length))))

    def __len__(self) -> int:
        return len(self.windows)

    def base_scale(self, height: int, width: int) -> float:
        """Resize factor before augmentation for a ``height x width`` sequence."""
        s = self.scale
        if self.max_size is not None and max(height, width) * s > self.max_size:
            s = self.max_size / max(height, width)
        return s

    def __getitem__(self, i: int) -> Window:
        if not -len(self) <= i < len(self):
            raise IndexError(f"window {i} out of range (dataset has {len(self)})")
        spec = self.windows[i]
        params = self.augment.sample() if self.augment is not None else IDENTITY
        return self.load_window(spec, params)

    def load_window(self, spec: WindowSpec, params: AugmentParams = IDENTITY) -> Window:
        """Load ``spec`` with the given augmentation parameters (deterministic)."""
        seq = self.index.annotations(spec.sequence)
        images: list[np.ndarray] = []
        raw_size = self._sizes.get(spec.sequence)
        size_source = "its annotations"
        for frame in spec.frames:
            path = self.index.image_path(spec.sequence, frame)
            image = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if image is None:
                raise DatasetLayoutError(f"{path}: cannot read the image")
            if raw_size is None:
                raw_size, size_source = image.shape[:2], f"frame {frame}"
                self._sizes[spec.sequence] = raw_size
            elif image.shape[:2] != raw_size:
                raise MotsFormatError(
                    path,
                    None,
                    f"image is {image.shape[0]}x{image.shape[1]} but sequence {spec.sequence} is "
                    f"{raw_size[0]}x{raw_size[1]} (from {size_source}); the image size must not change within a sequence",
                )
            images.append(image)
        h, w = raw_size
        size = scaled_size(h, w, self.base_scale(h, w) * params.scale)
        lut = photometric_lut(params)
        frames_out = np.empty((len(images), 3, size[0], size[1]), dtype=np.float32)
        targets: list[Target] = []
        for t, (frame, image) in enumerate(zip(spec.frames, images)):
            objects = seq.frames.get(frame, [])
            instances = [o for o in objects if o.class_id != IGNORE]
            ignores = [o for o in objects if o.class_id == IGNORE]
            masks = _decode_stack(instances, ignores, h, w)
            image, masks = augment_frame(image, masks, params, size)
            # Split the uint8 BGR planes, then uint8 -> float [0, 1] with brightness/gamma in one
            # table lookup per plane (cv2.LUT keeps the table's float depth), written straight
            # into the RGB slots of the CHW output.
            for channel, plane in zip((2, 1, 0), cv2.split(np.ascontiguousarray(image))):
                cv2.LUT(plane, lut, dst=frames_out[t, channel])
            targets.append(_frame_target(instances, masks, size))
        info: WindowInfo = {"sequence": spec.sequence, "frames": list(spec.frames)}
        return torch.from_numpy(frames_out), targets, info


def _decode_stack(instances: list[MotsObject], ignores: list[MotsObject], h: int, w: int) -> np.ndarray:
    """``uint8 [H, W, N + 1]``: the instance masks, then the union of the ignore regions."""
    out = np.zeros((h, w, len(instances) + 1), dtype=np.uint8)
    if instances:
        out[:, :, : len(instances)] = decode_rles([o.rle_dict for o in instances])
    if ignores:
        rle = ignores[0].rle_dict if len(ignores) == 1 else mask_utils.merge([o.rle_dict for o in ignores])
        out[:, :, -1] = decode_rles([rle])[:, :, 0]
    return out


def _frame_target(instances: list[MotsObject], masks: np.ndarray, size: tuple[int, int]) -> Target:
    """Target dict from transformed ``[H, W, N + 1]`` masks; objects left empty are dropped."""
    # copy(), not ascontiguousarray: an empty flipped view counts as contiguous yet keeps the
    # negative stride that torch.from_numpy rejects.
    inst = masks[:, :, :-1].transpose(2, 0, 1).copy()
    boxes, keep = boxes_from_masks(inst)
    labels = np.fromiter((o.class_id for o in instances), dtype=np.int64, count=len(instances))
    ids = np.fromiter((o.obj_id for o in instances), dtype=np.int64, count=len(instances))
    if not keep.all():
        inst, boxes, labels, ids = inst[keep], boxes[keep], labels[keep], ids[keep]
    return {
        "boxes": torch.from_numpy(boxes),
        "labels": torch.from_numpy(labels),
        "masks": torch.from_numpy(inst).reshape(-1, size[0], size[1]),
        "track_ids": torch.from_numpy(ids),
        "ignore_mask": torch.from_numpy(masks[:, :, -1].copy()),
    }


def collate_windows(batch: list[Window]) -> list[Window]:
    """DataLoader ``collate_fn``: keep the windows as a list (their sizes may differ)."""
    return list(batch)
