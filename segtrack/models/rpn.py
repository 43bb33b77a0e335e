"""Region proposal network that does not learn "background" inside ignore regions.

torchvision's `RegionProposalNetwork` with one change: anchors labelled negative whose box lies
mostly (> `ignore_overlap` of its area) inside the frame's `ignore_mask` become "don't care"
(label -1), so KITTI MOTS ignore regions (class 10: unlabelled cars/people, crowds) never teach
the RPN that objects there are background. Positives stay positives.
"""

from typing import Dict, List, Tuple

import torch
from torch import Tensor, nn
from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.rpn import RegionProposalNetwork
from torchvision.ops import boxes as box_ops


def ignore_fraction(boxes: Tensor, ignore_mask: Tensor) -> Tensor:
    """Fraction of each box's area (clipped to the image, whole pixels) covered by the ignore mask.

    boxes: Float[N, 4] x1y1x2y2 in pixels of `ignore_mask`'s frame; ignore_mask: UInt8/Bool[H, W]
    (non-zero = ignore). Returns Float[N] in [0, 1]; boxes of zero clipped area give 0.
    """
    if not bool(ignore_mask.any()):  # no ignore pixels (every procedural frame): no table needed
        return torch.zeros((boxes.shape[0],), dtype=boxes.dtype, device=boxes.device)
    return summed_area_ignore_fraction(boxes, ignore_mask)


def summed_area_ignore_fraction(boxes: Tensor, ignore_mask: Tensor) -> Tensor:
    """`ignore_fraction` by one summed-area table per frame and four lookups per box (any mask)."""
    height, width = ignore_mask.shape[0], ignore_mask.shape[1]
    table = torch.zeros((height + 1, width + 1), dtype=torch.float64, device=boxes.device)
    table[1:, 1:] = (ignore_mask.to(boxes.device) != 0).to(torch.float64).cumsum(0).cumsum(1)
    x1 = boxes[:, 0].floor().clamp(0, width).long()
    y1 = boxes[:, 1].floor().clamp(0, height).long()
    x2 = boxes[:, 2].ceil().clamp(0, width).long()
    y2 = boxes[:, 3].ceil().clamp(0, height).long()
    inside = table[y2, x2] - table[y1, x2] - table[y2, x1] + table[y1, x1]
    area = ((x2 - x1) * (y2 - y1)).to(torch.float64)
    frac = torch.where(area > 0, inside / area.clamp(min=1.0), torch.zeros_like(area))
    return frac.to(boxes.dtype)


class IgnoreAwareRPN(RegionProposalNetwork):
    """torchvision's RPN; targets may carry `ignore_mask` UInt8[H, W] (in the padded batch's pixels).

    Forward contract as torchvision's: (images: ImageList, features: Dict[str, Tensor[T,C,h,w]],
    targets) -> (proposals: List[Float[P_i, 4]], losses {loss_objectness, loss_rpn_box_reg}).
    """

    def __init__(
        self,
        anchor_generator: AnchorGenerator,
        head: nn.Module,
        fg_iou_thresh: float,
        bg_iou_thresh: float,
        batch_size_per_image: int,
        positive_fraction: float,
        pre_nms_top_n: Dict[str, int],
        post_nms_top_n: Dict[str, int],
        nms_thresh: float,
        score_thresh: float = 0.0,
        ignore_overlap: float = 0.5,
    ) -> None:
        super().__init__(
            anchor_generator,
            head,
            fg_iou_thresh,
            bg_iou_thresh,
            batch_size_per_image,
            positive_fraction,
            pre_nms_top_n,
            post_nms_top_n,
            nms_thresh,
            score_thresh,
        )
        self.ignore_overlap = ignore_overlap

    def assign_targets_to_anchors(
        self, anchors: List[Tensor], targets: List[Dict[str, Tensor]]
    ) -> Tuple[List[Tensor], List[Tensor]]:
        """Labels per anchor: 1 positive, 0 negative, -1 don't care (between thresholds or ignored)."""
        labels: List[Tensor] = []
        matched_gt_boxes: List[Tensor] = []
        for anchors_per_image, targets_per_image in zip(anchors, targets):
            gt_boxes = targets_per_image["boxes"]
            if gt_boxes.numel() == 0:
                matched = torch.zeros(anchors_per_image.shape, dtype=torch.float32, device=anchors_per_image.device)
                labels_per_image = torch.zeros(
                    (anchors_per_image.shape[0],), dtype=torch.float32, device=anchors_per_image.device
                )
            else:
                quality = box_ops.box_iou(gt_boxes, anchors_per_image)
                matched_idxs = self.proposal_matcher(quality)
                matched = gt_boxes[matched_idxs.clamp(min=0)]
                labels_per_image = (matched_idxs >= 0).to(torch.float32)
                labels_per_image[matched_idxs == self.proposal_matcher.BELOW_LOW_THRESHOLD] = 0.0
                labels_per_image[matched_idxs == self.proposal_matcher.BETWEEN_THRESHOLDS] = -1.0
            if "ignore_mask" in targets_per_image:
                frac = ignore_fraction(anchors_per_image, targets_per_image["ignore_mask"])
                labels_per_image[(labels_per_image == 0.0) & (frac > self.ignore_overlap)] = -1.0
            labels.append(labels_per_image)
            matched_gt_boxes.append(matched)
        return labels, matched_gt_boxes
