"""Input transform of the network: normalise, optionally resize, pad; map detections back.

Kept simpler than torchvision's GeneralizedRCNNTransform: a window is one tensor of equally sized
frames, so there is no per-image batching. The data layer already resizes, so by default
(`min_size = max_size = 0`) the input size is kept and only padding happens.
"""

import math
from typing import Dict, List, Optional, Tuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchvision.models.detection.image_list import ImageList

from segtrack.models.roi_align import paste_masks

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class SegTrackTransform(nn.Module):
    """images [T,3,H,W] in [0,1] -> ImageList(tensors [T,3,H',W'] normalised + zero-padded, sizes).

    Resize (when min_size > 0): scale = min(min_size / min(H, W), max_size / max(H, W)), bilinear;
    boxes scale with the image, masks and ignore masks resize by nearest neighbour. Padding (bottom
    and right) to a multiple of `size_divisible` keeps coordinates unchanged.
    """

    def __init__(self, min_size: int = 0, max_size: int = 0, size_divisible: int = 32) -> None:
        super().__init__()
        self.min_size = min_size
        self.max_size = max_size
        self.size_divisible = size_divisible
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def resized_size(self, height: int, width: int) -> Tuple[int, int]:
        if self.min_size <= 0:
            return height, width
        scale = min(float(self.min_size) / min(height, width), float(self.max_size) / max(height, width))
        return int(round(height * scale)), int(round(width * scale))

    def forward(
        self, images: Tensor, targets: Optional[List[Dict[str, Tensor]]] = None
    ) -> Tuple[ImageList, Optional[List[Dict[str, Tensor]]]]:
        height, width = images.shape[-2], images.shape[-1]
        x = (images - self.mean) / self.std
        new_h, new_w = self.resized_size(height, width)
        if new_h != height or new_w != width:
            x = F.interpolate(x, size=(new_h, new_w), mode="bilinear", align_corners=False)
            if targets is not None:
                targets = [self._resize_target(t, height, width, new_h, new_w) for t in targets]
        d = self.size_divisible
        pad_h = int(math.ceil(new_h / d) * d) - new_h
        pad_w = int(math.ceil(new_w / d) * d) - new_w
        if pad_h > 0 or pad_w > 0:
            x = F.pad(x, [0, pad_w, 0, pad_h])
            if targets is not None:
                # the ignore mask must cover the padded frame: the RPN/RoI sampler index it by box
                padded: List[Dict[str, Tensor]] = []
                for t in targets:
                    t = dict(t)
                    if "ignore_mask" in t:
                        t["ignore_mask"] = F.pad(t["ignore_mask"], [0, pad_w, 0, pad_h])
                    padded.append(t)
                targets = padded
        sizes: List[Tuple[int, int]] = [(new_h, new_w) for _ in range(images.shape[0])]
        return ImageList(x, sizes), targets

    def _resize_target(self, t: Dict[str, Tensor], h: int, w: int, new_h: int, new_w: int) -> Dict[str, Tensor]:
        out = dict(t)
        boxes = t["boxes"]
        scale = torch.tensor([new_w / w, new_h / h, new_w / w, new_h / h], dtype=boxes.dtype, device=boxes.device)
        out["boxes"] = t["boxes"] * scale
        if "masks" in t:
            m = t["masks"]
            out["masks"] = F.interpolate(m[:, None].float(), size=(new_h, new_w), mode="nearest")[:, 0].to(m.dtype)
        if "ignore_mask" in t:
            m = t["ignore_mask"]
            out["ignore_mask"] = F.interpolate(m[None, None].float(), size=(new_h, new_w), mode="nearest")[0, 0].to(
                m.dtype
            )
        return out

    def postprocess(
        self, detections: List[Dict[str, Tensor]], image_sizes: List[Tuple[int, int]], original_size: Tuple[int, int]
    ) -> List[Dict[str, Tensor]]:
        """Boxes back to the input size; box-frame mask probabilities (M x M) pasted to [N, 1, H, W] of the input."""
        out: List[Dict[str, Tensor]] = []
        for det, size in zip(detections, image_sizes):
            boxes = det["boxes"]
            ratio_h = float(original_size[0]) / float(size[0])
            ratio_w = float(original_size[1]) / float(size[1])
            if ratio_h != 1.0 or ratio_w != 1.0:
                scale = torch.tensor([ratio_w, ratio_h, ratio_w, ratio_h], dtype=boxes.dtype, device=boxes.device)
                boxes = boxes * scale
            res = dict(det)
            res["boxes"] = boxes
            res["masks"] = paste_masks(det["masks"], boxes, original_size[0], original_size[1])
            out.append(res)
        return out
