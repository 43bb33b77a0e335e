"""Pixel-exact RoI pooling, mask targets and mask pasting.

Coordinates: boxes are ``x1, y1, x2, y2`` in pixel-edge coordinates (the data layer's ``x + w``):
pixel ``i`` covers ``[i, i + 1)`` and its centre sits at ``i + 0.5``. A 28x28 mask predicted for a
box describes that box exactly: mask cell ``j`` is centred at ``x1 + (j + 0.5) * (x2 - x1) / 28``.

torchvision's Mask R-CNN pieces keep the legacy convention instead (RoIAlign with
``aligned=False`` for features and mask targets; ``paste_masks_in_image`` with the old "+1" box
size). Each offsets masks by about half a pixel, which large COCO objects hardly notice but small
ones do: on the procedural val split at 96x192, pasting *perfect* 28x28 targets back reaches a
mean mask IoU of only 0.82 for pedestrians and 0.89 for cars with the torchvision pair, and 0.999
for both with the functions here (``tests/test_roi_align.py`` checks the round trip).

- :class:`PyramidRoIAlign`: RoIAlign (``aligned=True``) over one or several feature levels with
  known strides; FPN level assignment as in the FPN paper (``k = floor(4 + log2(sqrt(wh) / 224))``).
  Training on the CPU pools small maps with :func:`separable_roi_align` (same numbers, faster
  backward pass).
- :func:`project_masks`: gt masks -> ``[R, M, M]`` soft targets inside their RoIs.
- :func:`mask_loss`: Mask R-CNN's per-class binary cross-entropy on those targets.
- :func:`paste_masks`: ``[N, 1, M, M]`` box-frame probabilities -> ``[N, 1, H, W]`` image masks.

All are TorchScript-compatible.
"""

import math
from typing import Dict, List, Tuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchvision.ops import roi_align


def _interpolation_matrix(lo: Tensor, hi: Tensor, size: int, output_size: int, sampling_ratio: int) -> Tensor:
    """Per-RoI ``[R, output_size, size]`` weights along one axis: row ``p`` averages the bilinear
    weights of the bin's ``sampling_ratio`` sample points (torchvision's ``aligned=True`` rules:
    samples beyond ``[-1, size]`` count as 0, coordinates are clamped into the map)."""
    r = lo.shape[0]
    start = lo - 0.5
    bin_size = (hi - 0.5 - start) / float(output_size)
    g = torch.arange(output_size * sampling_ratio, device=lo.device, dtype=lo.dtype)
    offsets = torch.div(g, sampling_ratio, rounding_mode="floor") + (torch.remainder(g, sampling_ratio) + 0.5) / float(sampling_ratio)
    pos = start[:, None] + offsets[None, :] * bin_size[:, None]
    valid = ((pos >= -1.0) & (pos <= float(size))).to(lo.dtype)
    pos = pos.clamp(min=0.0)
    low = pos.floor().to(torch.int64)
    at_edge = low >= size - 1
    low = torch.where(at_edge, torch.full_like(low, size - 1), low)
    pos = torch.where(at_edge, low.to(pos.dtype), pos)
    high = torch.where(at_edge, low, low + 1)
    frac = pos - low.to(pos.dtype)
    weights = torch.zeros((r, output_size * sampling_ratio, size), device=lo.device, dtype=lo.dtype)
    weights.scatter_add_(2, low[:, :, None], ((1.0 - frac) * valid)[:, :, None])
    weights.scatter_add_(2, high[:, :, None], (frac * valid)[:, :, None])
    return weights.view(r, output_size, sampling_ratio, size).mean(dim=2)


def separable_roi_align(features: Tensor, rois: Tensor, output_size: int, spatial_scale: float, sampling_ratio: int) -> Tensor:
    """``torchvision.ops.roi_align(..., aligned=True)`` for ``sampling_ratio > 0``, as matrix products.

    Bilinear sampling on a regular grid is separable: the pooled map of a RoI is
    ``A_y @ F @ A_x^T`` with per-RoI interpolation matrices ``A_y [P, h]`` and ``A_x [P, w]``. Its
    backward pass is two more matrix products instead of torchvision's serial scatter: 3-4x faster
    on the CPU for the demo's maps, 1.19x for its whole training step (``bench/train_step.py``),
    at the price of touching every column of the map: use it for small maps only (:func:`pool_rois`
    decides).
    """
    t, c, h, w = features.shape
    r = rois.shape[0]
    out = torch.zeros((r, c, output_size, output_size), device=features.device, dtype=features.dtype)
    if r == 0:
        return out
    boxes = rois[:, 1:].to(features.dtype) * spatial_scale
    ay = _interpolation_matrix(boxes[:, 1], boxes[:, 3], h, output_size, sampling_ratio)
    ax = _interpolation_matrix(boxes[:, 0], boxes[:, 2], w, output_size, sampling_ratio)
    frame = rois[:, 0].to(torch.int64)
    for i in range(t):
        idx = torch.where(frame == i)[0]
        n = idx.shape[0]
        if n == 0:
            continue
        # [n * P, h] @ [h, c * w] -> [n, c, P, w] @ [n, 1, w, P] -> [n, c, P, P]
        rows = (ay[idx].reshape(n * output_size, h) @ features[i].permute(1, 0, 2).reshape(h, c * w))
        rows = rows.view(n, output_size, c, w).permute(0, 2, 1, 3)
        out[idx] = torch.matmul(rows, ax[idx].transpose(1, 2)[:, None])
    return out


def pool_rois(
    features: Tensor, rois: Tensor, output_size: int, spatial_scale: float, sampling_ratio: int,
    max_elements: int = 1 << 24,
) -> Tensor:
    """RoIAlign (``aligned=True``): :func:`separable_roi_align` when training on the CPU with a
    fixed ``sampling_ratio`` and an intermediate (RoIs x output_size x channels x width) of at most
    ``max_elements`` (64 MB in float32), else torchvision's kernel."""
    small = rois.shape[0] * output_size * features.shape[1] * features.shape[3] <= max_elements
    if features.requires_grad and features.device.type == "cpu" and sampling_ratio > 0 and small:
        return separable_roi_align(features, rois, output_size, spatial_scale, sampling_ratio)
    return roi_align(features, rois, [output_size, output_size], spatial_scale, sampling_ratio, True)


def boxes_to_rois(boxes: List[Tensor]) -> Tensor:
    """Per-frame boxes ``[N_t, 4]`` -> RoIAlign's ``[sum N_t, 5]`` (frame index, x1, y1, x2, y2)."""
    parts: List[Tensor] = []
    for i, b in enumerate(boxes):
        parts.append(torch.cat([torch.full((b.shape[0], 1), float(i), dtype=b.dtype, device=b.device), b], dim=1))
    return torch.cat(parts, dim=0)


class PyramidRoIAlign(nn.Module):
    """RoIAlign with the half-pixel correction over feature levels of known strides.

    forward(features: Dict[str, Tensor[T, C, h, w]], boxes: List[Float[N_t, 4]] (one list entry per
    frame, image coordinates), image_shapes) -> Tensor[sum N_t, C, output_size, output_size].
    With several levels each box is pooled from level ``floor(canonical_level + log2(sqrt(w*h) /
    canonical_size))``, clamped to the available levels (level k has stride ``2**k``).
    """

    def __init__(
        self,
        featmap_names: List[str],
        strides: List[int],
        output_size: int,
        sampling_ratio: int = 2,
        canonical_size: int = 224,
        canonical_level: int = 4,
    ) -> None:
        super().__init__()
        if len(featmap_names) != len(strides) or not featmap_names:
            raise ValueError(f"PyramidRoIAlign: need one stride per level, got {featmap_names} and {strides}")
        for i, s in enumerate(strides):
            if s < 1 or (s & (s - 1)) != 0 or (i > 0 and s != 2 * strides[i - 1]):
                raise ValueError(f"PyramidRoIAlign: strides must be powers of two doubling per level, got {strides}")
        self.featmap_names = list(featmap_names)
        self.scales: List[float] = [1.0 / float(s) for s in strides]
        self.output_size = int(output_size)
        self.sampling_ratio = int(sampling_ratio)
        self.k_min = int(round(math.log2(strides[0])))
        self.k_max = int(round(math.log2(strides[-1])))
        self.canonical_size = float(canonical_size)
        self.canonical_level = float(canonical_level)

    def levels(self, rois: Tensor) -> Tensor:
        """Level index (0 = finest) of each RoI ``[R, 5]``."""
        w = (rois[:, 3] - rois[:, 1]).clamp(min=1e-6)
        h = (rois[:, 4] - rois[:, 2]).clamp(min=1e-6)
        k = torch.floor(self.canonical_level + torch.log2(torch.sqrt(w * h) / self.canonical_size) + 1e-6)
        k = torch.clamp(k, min=float(self.k_min), max=float(self.k_max))
        return (k - float(self.k_min)).to(torch.int64)

    def forward(self, features: Dict[str, Tensor], boxes: List[Tensor], image_shapes: List[Tuple[int, int]]) -> Tensor:
        rois = boxes_to_rois(boxes)
        if len(self.featmap_names) == 1:
            return pool_rois(features[self.featmap_names[0]], rois, self.output_size, self.scales[0], self.sampling_ratio)
        first = features[self.featmap_names[0]]
        result = torch.zeros(
            (rois.shape[0], first.shape[1], self.output_size, self.output_size), dtype=first.dtype, device=first.device
        )
        levels = self.levels(rois)
        for i, name in enumerate(self.featmap_names):
            idx = torch.where(levels == i)[0]
            if idx.numel() > 0:
                pooled = pool_rois(features[name], rois[idx], self.output_size, self.scales[i], self.sampling_ratio)
                result[idx] = pooled.to(result.dtype)
        return result


def project_masks(gt_masks: Tensor, boxes: Tensor, matched: Tensor, size: int) -> Tensor:
    """Soft ``[R, size, size]`` targets: gt mask ``matched[r]`` of ``gt_masks [G, H, W]`` inside ``boxes[r]``."""
    rois = torch.cat([matched[:, None].to(boxes.dtype), boxes], dim=1)
    return roi_align(gt_masks[:, None].to(boxes.dtype), rois, [size, size], 1.0, 0, True)[:, 0]


def mask_loss(
    mask_logits: Tensor, proposals: List[Tensor], gt_masks: List[Tensor], gt_labels: List[Tensor], matched: List[Tensor]
) -> Tensor:
    """Binary cross-entropy of each positive RoI's own-class mask logits ``[R, K, M, M]`` against
    its gt mask projected into the RoI (targets from :func:`project_masks`)."""
    size = mask_logits.shape[-1]
    labels = [lab[idx] for lab, idx in zip(gt_labels, matched)]
    targets = [project_masks(m, p, i, size) for m, p, i in zip(gt_masks, proposals, matched)]
    label_cat = torch.cat(labels, dim=0)
    target_cat = torch.cat(targets, dim=0)
    if target_cat.numel() == 0:
        return mask_logits.sum() * 0
    index = torch.arange(label_cat.shape[0], device=label_cat.device)
    return F.binary_cross_entropy_with_logits(mask_logits[index, label_cat], target_cat)


def paste_masks(masks: Tensor, boxes: Tensor, height: int, width: int) -> Tensor:
    """Box-frame mask probabilities ``[N, 1, M, M]`` -> image-frame ``[N, 1, height, width]``.

    Each image pixel inside a box samples the mask bilinearly at its centre; pixels outside every
    box are 0. Only the pixels each box covers are computed.
    """
    n = masks.shape[0]
    out = torch.zeros((n, 1, height, width), dtype=masks.dtype, device=masks.device)
    cpu_boxes = boxes.detach().to(torch.float64).cpu()
    for i in range(n):
        x1 = float(cpu_boxes[i, 0])
        y1 = float(cpu_boxes[i, 1])
        x2 = float(cpu_boxes[i, 2])
        y2 = float(cpu_boxes[i, 3])
        c0 = max(int(math.floor(x1)), 0)
        c1 = min(int(math.ceil(x2)), width)
        r0 = max(int(math.floor(y1)), 0)
        r1 = min(int(math.ceil(y2)), height)
        if c1 <= c0 or r1 <= r0 or x2 <= x1 or y2 <= y1:
            continue
        xs = (torch.arange(c0, c1, device=masks.device, dtype=torch.float64) + 0.5 - x1) * (2.0 / (x2 - x1)) - 1.0
        ys = (torch.arange(r0, r1, device=masks.device, dtype=torch.float64) + 0.5 - y1) * (2.0 / (y2 - y1)) - 1.0
        grid = torch.stack(
            [xs[None, :].expand(r1 - r0, c1 - c0), ys[:, None].expand(r1 - r0, c1 - c0)], dim=2
        )[None].to(masks.dtype)
        sampled = F.grid_sample(masks[i : i + 1], grid, mode="bilinear", padding_mode="zeros", align_corners=False)
        out[i, :, r0:r1, c0:c1] = sampled[0]
    return out
