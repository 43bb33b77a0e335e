"""RoI heads: class + class-agnostic box, 28x28 mask, association vector; ignore-aware RoI sampling.

Built on torchvision's `RoIHeads` (matcher, balanced sampler, box coder, `fastrcnn_loss`,
`maskrcnn_loss`, `postprocess_detections`) with our own forward, because Track R-CNN adds the
association head and shares conv5 between the box and mask branches in the C4 layout:

- C4 (Track R-CNN): RoIAlign 14x14 on C4 -> conv5 (`Res5Head`, -> 7x7) -> average pool -> class +
  box; the same 7x7 conv5 map -> two 2x2 stride-2 deconvs -> 28x28 mask features.
- FPN: RoIAlign 7x7 -> two FC layers (torchvision `TwoMLPHead`) -> class + box; RoIAlign 14x14 ->
  four 3x3 convs (torchvision `MaskRCNNHeads`) -> one deconv -> 28x28 mask features.
- Optional (`mask_image_detail`, either layout): `MaskDetailHead` fuses the 28x28 mask features
  with the frame's pixels inside the RoI (the normalised input frames, `forward`'s `images`).
- Optional (`mask_resolution: 56`): `MaskRefineHead` upsamples the 28x28 mask logits to 56x56 and
  corrects them from the pixels; the mask loss and the output masks are then 56x56.

Box regression is class-agnostic (Track R-CNN): one 4-vector per RoI, repeated per class so
torchvision's loss and post-processing apply unchanged (every class decodes the same box).

In training, the mask and association heads see the sampled foreground RoIs of each frame (at
most `mask_rois_per_image` of them when that is > 0: a random subset spread evenly over the gt
objects, `balanced_subset`). Sampled RoIs labelled background whose box lies mostly
(> `ignore_overlap`) inside the frame's ignore mask become "don't care" (never sampled).
Association vectors are computed for the same foreground RoIs of every frame; their triplet loss
runs over the whole window.
At inference the mask and association branches run on the final detections (after NMS), less
those scoring below ``min_output_score`` (default 0: none are left out): a caller whose tracker
can never use a detection below some score sets it, and the heads, the paste into the frame and
the resize to the source size skip those detections (they are not returned). The
box head runs on the final boxes a second time only where something reads its output: the conv5
map of the C4 layout (the mask head's input) or the RoI vectors of `association_source: roi`.
In the FPN layout with vectors from the mask, nothing does, and the box head runs once.
"""

from typing import Dict, List, Optional, Tuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchvision.models.detection.faster_rcnn import TwoMLPHead
from torchvision.models.detection.mask_rcnn import MaskRCNNHeads
from torchvision.models.detection.roi_heads import RoIHeads, fastrcnn_loss, maskrcnn_inference

from segtrack.models.association import AssociationHead, batch_hard_triplet_loss, mask_weighted_pool
from segtrack.models.backbone import Res5Head
from segtrack.models.roi_align import boxes_to_rois, mask_loss, pool_rois
from segtrack.models.rpn import ignore_fraction


def balanced_subset(groups: Tensor, k: int) -> Tensor:
    """Indices of ``k`` elements of ``groups`` [N] (k <= N), spread as evenly as possible over its values.

    Elements are taken round-robin over the groups (every group's first element, then every
    group's second, ...), in random order within a group and within a round. For the mask RoIs,
    ``groups`` are the matched gt indices: a large object overlaps many more positive proposals
    than a small, occluded one, so a plain random subset would train the mask head mostly on the
    large objects.
    """
    n = groups.numel()
    perm = torch.randperm(n, device=groups.device)
    sorted_groups, order = torch.sort(groups[perm], stable=True)
    position = torch.arange(n, device=groups.device)
    first = torch.ones(n, dtype=torch.bool, device=groups.device)
    first[1:] = sorted_groups[1:] != sorted_groups[:-1]
    group_start = torch.cummax(torch.where(first, position, torch.zeros_like(position)), 0)[0]
    rank = torch.empty_like(position)
    rank[order] = position - group_start
    # within a round, a fresh random order (the position in perm would favour the larger groups)
    tiebreak = torch.randperm(n, device=groups.device)
    return perm[torch.argsort(rank * n + tiebreak)[:k]]


class C4BoxHead(nn.Module):
    """x [R, C4, 14, 14] -> (pooled [R, C5], conv5 map [R, C5, 7, 7]); the map feeds the mask head."""

    def __init__(self, res5: Res5Head) -> None:
        super().__init__()
        self.res5 = res5
        self.out_features: int = res5.out_channels

    def forward(self, x: Tensor) -> Tuple[Tensor, Tensor]:
        spatial = self.res5(x)
        return spatial.mean(dim=(2, 3)), spatial


class FPNBoxHead(nn.Module):
    """x [R, C, 7, 7] -> (representation [R, 1024], empty map); the FPN mask branch pools its own."""

    def __init__(self, in_channels: int, resolution: int = 7, representation: int = 1024) -> None:
        super().__init__()
        self.mlp = TwoMLPHead(in_channels * resolution * resolution, representation)
        self.out_features: int = representation

    def forward(self, x: Tensor) -> Tuple[Tensor, Tensor]:
        return self.mlp(x), x.new_zeros((0,))


class C4MaskHead(nn.Module):
    """conv5 map [R, C5, 7, 7] -> mask features [R, channels, 28, 28] (two 2x2 stride-2 deconvs + ReLU)."""

    def __init__(self, in_channels: int, channels: int = 256) -> None:
        super().__init__()
        self.up1 = nn.ConvTranspose2d(in_channels, channels, 2, stride=2)
        self.up2 = nn.ConvTranspose2d(channels, channels, 2, stride=2)
        self.relu = nn.ReLU(inplace=True)
        for m in (self.up1, self.up2):
            nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            nn.init.zeros_(m.bias)

    def forward(self, x: Tensor) -> Tensor:
        return self.relu(self.up2(self.relu(self.up1(x))))


class FPNMaskHead(nn.Module):
    """RoIAlign 14x14 [R, C, 14, 14] -> four 3x3 convs -> deconv -> mask features [R, channels, 28, 28]."""

    def __init__(self, in_channels: int, channels: int = 256) -> None:
        super().__init__()
        self.convs = MaskRCNNHeads(in_channels, [channels] * 4, 1)
        self.up = nn.ConvTranspose2d(channels, channels, 2, stride=2)
        self.relu = nn.ReLU(inplace=True)
        nn.init.kaiming_normal_(self.up.weight, mode="fan_out", nonlinearity="relu")
        nn.init.zeros_(self.up.bias)

    def forward(self, x: Tensor) -> Tensor:
        return self.relu(self.up(self.convs(x)))


class PixelResidual(nn.Module):
    """x [R, C, S, S] + an S x S RoIAlign of the frame's pixels in each RoI -> x corrected:
    ``x + conv_b(relu(conv_a([x, pixels])))`` with ``conv_b`` zero-initialised, so the block starts
    as the identity. The pixels are sampled at stride 1, finer than any feature map."""

    def __init__(self, channels: int, hidden: int, image_channels: int = 3) -> None:
        super().__init__()
        self.conv_a = nn.Conv2d(channels + image_channels, hidden, 3, padding=1)
        self.conv_b = nn.Conv2d(hidden, channels, 3, padding=1)
        nn.init.kaiming_normal_(self.conv_a.weight, mode="fan_out", nonlinearity="relu")
        nn.init.zeros_(self.conv_a.bias)
        nn.init.zeros_(self.conv_b.weight)
        nn.init.zeros_(self.conv_b.bias)

    def forward(self, x: Tensor, image: Tensor, boxes: List[Tensor]) -> Tensor:
        pixels = pool_rois(image, boxes_to_rois(boxes).to(image.dtype), x.shape[-1], 1.0, 2).to(x.dtype)
        return x + self.conv_b(torch.relu(self.conv_a(torch.cat([x, pixels], dim=1))))


class MaskDetailHead(PixelResidual):
    """Mask features [R, C, M, M] + the frame's pixels inside each RoI -> refined [R, C, M, M].

    The pixels are a M x M RoIAlign of the (normalised) input frame at stride 1, i.e. finer than
    any feature map: small objects (a 15-px-wide pedestrian covers four cells of the stride-4
    level) get their mask edges from the image. ``f + conv_b(relu(conv_a([f, pixels])))`` with
    ``conv_b`` zero-initialised, so the head starts as the identity. No ReLU after the sum: with
    one, a run could push every sum below zero early on and the masks (and the mask-weighted
    association vectors) never learned again (mask loss flat at 0.65 for a whole demo run).
    """

    def __init__(self, channels: int, image_channels: int = 3) -> None:
        super().__init__(channels, channels, image_channels)


class MaskRefineHead(nn.Module):
    """Mask logits [R, K, M, M] + the frame's pixels -> logits [R, K, 2M, 2M].

    Bilinear 2x upsampling of the logits, then a :class:`PixelResidual` correction from a 2M x 2M
    RoIAlign of the pixels (it starts as plain upsampling). At 28x28 a 50-px-wide car gets one
    mask cell per 1.8 px; a 56x56 mask has a cell per pixel, and the convs see few channels, so
    they cost little.
    """

    def __init__(self, num_classes: int, image_channels: int = 3, channels: int = 16) -> None:
        super().__init__()
        self.correct = PixelResidual(num_classes, channels, image_channels)

    def forward(self, mask_logits: Tensor, image: Tensor, boxes: List[Tensor]) -> Tensor:
        size = mask_logits.shape[-1] * 2
        up = F.interpolate(mask_logits, size=[size, size], mode="bilinear", align_corners=False)
        return self.correct(up, image, boxes)


class ClassAgnosticBoxPredictor(nn.Module):
    """x [R, D] -> (class logits [R, num_classes], box deltas [R, 4 * num_classes], the same 4 per class)."""

    def __init__(self, in_features: int, num_classes: int) -> None:
        super().__init__()
        self.num_classes = num_classes
        self.cls_score = nn.Linear(in_features, num_classes)
        self.bbox_pred = nn.Linear(in_features, 4)
        nn.init.normal_(self.cls_score.weight, std=0.01)
        nn.init.normal_(self.bbox_pred.weight, std=0.001)
        nn.init.zeros_(self.cls_score.bias)
        nn.init.zeros_(self.bbox_pred.bias)

    def forward(self, x: Tensor) -> Tuple[Tensor, Tensor]:
        return self.cls_score(x), self.bbox_pred(x).repeat(1, self.num_classes)


def scoring_at_least(
    boxes: List[Tensor], scores: List[Tensor], labels: List[Tensor], floor: float
) -> Tuple[List[Tensor], List[Tensor], List[Tensor]]:
    """Per frame, the detections whose score is ``>= floor``, in their order.

    Scores are compared in float32, as the tracker compares its thresholds (``float32`` scores
    against a Python float), so a detection the tracker would accept is never left out.
    """
    kept_boxes: List[Tensor] = []
    kept_scores: List[Tensor] = []
    kept_labels: List[Tensor] = []
    for b, s, lab in zip(boxes, scores, labels):
        keep = torch.where(s.float() >= floor)[0]
        kept_boxes.append(b[keep])
        kept_scores.append(s[keep])
        kept_labels.append(lab[keep])
    return kept_boxes, kept_scores, kept_labels


# In eval, the box head runs frame by frame once a window holds more RoIs than this: C4's conv5 on
# a window of 8 x 1,000 proposals (14x14x1024 each) would hold ~20 GB of activations at once.
EVAL_BOX_CHUNK = 1024


class TrackRoIHeads(RoIHeads):
    """Box/class, mask and association heads.

    forward(features: Dict[str, Tensor[T, C, h, w]], proposals: List[Float[P_t, 4]],
    image_shapes: List[(h, w)], targets, images: Tensor[T, 3, H, W] (the normalised, padded input
    frames; needed by a mask detail or refine head)) -> (detections, losses).
    Training: detections [], losses {loss_classifier, loss_box_reg, loss_mask, loss_association}.
    Eval: per frame {boxes [N,4], labels [N], scores [N], masks [N,1,M,M] probabilities in box
    coordinates (M = 28, or 56 with a refine head; pasted to the image by the transform),
    embeddings [N, embedding_dim]}, losses {}; detections scoring below ``min_output_score``
    (an attribute, default 0.0) are left out after NMS, before the mask and association heads.
    """

    def __init__(
        self,
        box_roi_pool: nn.Module,
        box_head: nn.Module,
        box_predictor: nn.Module,
        mask_roi_pool: Optional[nn.Module],
        mask_head: nn.Module,
        mask_predictor: nn.Module,
        association_head: AssociationHead,
        association_source: str = "roi",
        fg_iou_thresh: float = 0.5,
        bg_iou_thresh: float = 0.5,
        batch_size_per_image: int = 64,
        positive_fraction: float = 0.25,
        score_thresh: float = 0.05,
        nms_thresh: float = 0.5,
        detections_per_img: int = 100,
        ignore_overlap: float = 0.5,
        triplet_margin: float = 0.2,
        mask_rois_per_image: int = 0,
        mask_detail: Optional[nn.Module] = None,
        mask_refine: Optional[nn.Module] = None,
    ) -> None:
        super().__init__(
            box_roi_pool,
            box_head,
            box_predictor,
            fg_iou_thresh,
            bg_iou_thresh,
            batch_size_per_image,
            positive_fraction,
            None,
            score_thresh,
            nms_thresh,
            detections_per_img,
            mask_roi_pool=mask_roi_pool,
            mask_head=mask_head,
            mask_predictor=mask_predictor,
        )
        if association_source not in ("roi", "mask"):
            raise ValueError(f"association_source {association_source!r}: expected roi or mask")
        self.association_head = association_head
        self.mask_source = association_source == "mask"
        self.ignore_overlap = ignore_overlap
        self.triplet_margin = triplet_margin
        self.mask_rois_per_image = mask_rois_per_image
        self.mask_detail = mask_detail
        self.mask_refine = mask_refine
        self.eval_box_chunk: int = EVAL_BOX_CHUNK
        # Eval: the lowest score a caller can use (its tracker's floor); 0.0 returns every detection.
        self.min_output_score: float = 0.0

    def sample_rois(
        self, proposals: List[Tensor], targets: List[Dict[str, Tensor]]
    ) -> Tuple[List[Tensor], List[Tensor], List[Tensor], List[Tensor]]:
        """torchvision's `select_training_samples` plus ignore regions.

        Returns per frame: sampled RoIs [S,4], matched gt index [S], labels [S] (0 background),
        box regression targets [S,4].
        """
        dtype = proposals[0].dtype
        device = proposals[0].device
        gt_boxes = [t["boxes"].to(dtype) for t in targets]
        gt_labels = [t["labels"] for t in targets]
        proposals = self.add_gt_proposals(proposals, gt_boxes)
        matched_idxs, labels = self.assign_targets_to_proposals(proposals, gt_boxes, gt_labels)
        for i, t in enumerate(targets):
            if "ignore_mask" in t:
                frac = ignore_fraction(proposals[i], t["ignore_mask"])
                labels[i][(labels[i] == 0) & (frac > self.ignore_overlap)] = -1
        sampled = self.subsample(labels)
        matched_gt_boxes: List[Tensor] = []
        for i in range(len(proposals)):
            keep = sampled[i]
            proposals[i] = proposals[i][keep]
            labels[i] = labels[i][keep]
            matched_idxs[i] = matched_idxs[i][keep]
            boxes_i = gt_boxes[i]
            if boxes_i.numel() == 0:
                boxes_i = torch.zeros((1, 4), dtype=dtype, device=device)
            matched_gt_boxes.append(boxes_i[matched_idxs[i]])
        regression_targets = self.box_coder.encode(matched_gt_boxes, proposals)
        return proposals, matched_idxs, labels, regression_targets

    def _box_features(
        self, features: Dict[str, Tensor], boxes: List[Tensor], image_shapes: List[Tuple[int, int]]
    ) -> Tuple[Tensor, Tensor]:
        """Box head on per-frame boxes -> (representation [R, D], map: conv5 [R, C5, 7, 7] in C4,
        empty in FPN). In eval, frame by frame when the window holds more than ``eval_box_chunk``
        (``EVAL_BOX_CHUNK``) RoIs (the same numbers per RoI, a frame's activations at a time)."""
        total = 0
        for b in boxes:
            total += b.shape[0]
        if self.training or total <= self.eval_box_chunk or len(boxes) == 1:
            return self.box_head(self.box_roi_pool(features, boxes, image_shapes))
        reprs: List[Tensor] = []
        maps: List[Tensor] = []
        for i in range(len(boxes)):
            only: List[Tensor] = []
            for j in range(len(boxes)):
                only.append(boxes[j] if j == i else boxes[j][:0])
            r, m = self.box_head(self.box_roi_pool(features, only, image_shapes))
            reprs.append(r)
            maps.append(m)
        return torch.cat(reprs, dim=0), torch.cat(maps, dim=0)

    def _mask_features(
        self,
        features: Dict[str, Tensor],
        boxes: List[Tensor],
        image_shapes: List[Tuple[int, int]],
        box_map: Tensor,
        images: Optional[Tensor],
    ) -> Tensor:
        """Mask features [R, C, 28, 28]: from the conv5 map (C4) or a 14x14 RoIAlign (FPN), refined
        with the frame's pixels (``images``, the normalised input frames) when the heads have a mask
        detail head."""
        if self.mask_roi_pool is not None:
            x = self.mask_roi_pool(features, boxes, image_shapes)
        else:
            x = box_map
        if self.mask_head is None:
            raise RuntimeError("TrackRoIHeads needs a mask head")
        x = self.mask_head(x)
        detail = self.mask_detail
        if detail is not None:
            if images is None:
                raise RuntimeError("TrackRoIHeads: the mask detail head needs the input frames (images)")
            x = detail(x, images, boxes)
        return x

    def _mask_logits(self, mask_features: Tensor) -> Tensor:
        if self.mask_predictor is not None:
            return self.mask_predictor(mask_features)
        raise RuntimeError("TrackRoIHeads needs a mask predictor")

    def _refined(self, mask_logits: Tensor, images: Optional[Tensor], boxes: List[Tensor]) -> Tensor:
        """The output-resolution logits: ``mask_logits`` itself, or 2x finer with a refine head."""
        refine = self.mask_refine
        if refine is None:
            return mask_logits
        if images is None:
            raise RuntimeError("TrackRoIHeads: the mask refine head needs the input frames (images)")
        return refine(mask_logits, images, boxes)

    def _embed(self, box_repr: Tensor, mask_features: Tensor, mask_prob: Tensor) -> Tensor:
        """Association vectors [R, D] from box features (roi) or mask-weighted mask features (mask).

        mask_prob [R, 1, 28, 28] is detached: the association loss must not reshape the masks.
        """
        if self.mask_source:
            return self.association_head(mask_weighted_pool(mask_features, mask_prob.detach()))
        return self.association_head(box_repr)

    def forward(
        self,
        features: Dict[str, Tensor],
        proposals: List[Tensor],
        image_shapes: List[Tuple[int, int]],
        targets: Optional[List[Dict[str, Tensor]]] = None,
        images: Optional[Tensor] = None,
    ) -> Tuple[List[Dict[str, Tensor]], Dict[str, Tensor]]:
        result: List[Dict[str, Tensor]] = []
        losses: Dict[str, Tensor] = {}
        if self.training:
            if targets is None:
                raise ValueError("TrackRoIHeads: targets are required in training mode")
            proposals, matched_idxs, labels, regression_targets = self.sample_rois(proposals, targets)
            box_repr, box_map = self.box_head(self.box_roi_pool(features, proposals, image_shapes))
            class_logits, box_regression = self.box_predictor(box_repr)
            loss_classifier, loss_box_reg = fastrcnn_loss(class_logits, box_regression, labels, regression_targets)

            # foreground RoIs: masks and association vectors
            pos_proposals: List[Tensor] = []
            pos_matched: List[Tensor] = []
            flat_pos: List[Tensor] = []
            pos_labels: List[Tensor] = []
            pos_ids: List[Tensor] = []
            offset = 0
            for i in range(len(proposals)):
                pos = torch.where(labels[i] > 0)[0]
                if self.mask_rois_per_image > 0 and pos.numel() > self.mask_rois_per_image:
                    pos = pos[balanced_subset(matched_idxs[i][pos], self.mask_rois_per_image)]
                pos_proposals.append(proposals[i][pos])
                pos_matched.append(matched_idxs[i][pos])
                flat_pos.append(pos + offset)
                pos_labels.append(labels[i][pos])
                pos_ids.append(targets[i]["track_ids"][matched_idxs[i][pos]])
                offset += proposals[i].shape[0]
            flat = torch.cat(flat_pos)
            pos_map = box_map[flat] if self.mask_roi_pool is None else box_map
            mask_features = self._mask_features(features, pos_proposals, image_shapes, pos_map, images)
            mask_logits = self._mask_logits(mask_features)
            gt_masks = [t["masks"] for t in targets]
            gt_labels = [t["labels"] for t in targets]
            output_logits = self._refined(mask_logits, images, pos_proposals)
            loss_mask = mask_loss(output_logits, pos_proposals, gt_masks, gt_labels, pos_matched)

            all_labels = torch.cat(pos_labels)
            index = torch.arange(all_labels.shape[0], device=all_labels.device)
            mask_prob = mask_logits[index, all_labels][:, None].sigmoid()
            embeddings = self._embed(box_repr[flat], mask_features, mask_prob)
            loss_association = batch_hard_triplet_loss(
                embeddings, torch.cat(pos_ids), all_labels, self.triplet_margin
            )
            losses = {
                "loss_classifier": loss_classifier,
                "loss_box_reg": loss_box_reg,
                "loss_mask": loss_mask,
                "loss_association": loss_association,
            }
            return result, losses

        box_repr, _ = self._box_features(features, proposals, image_shapes)
        class_logits, box_regression = self.box_predictor(box_repr)
        boxes, scores, labels = self.postprocess_detections(class_logits, box_regression, proposals, image_shapes)
        # after NMS and the top-n cut, so the detections kept are exactly those the full list has above the floor
        if self.min_output_score > 0.0:
            boxes, scores, labels = scoring_at_least(boxes, scores, labels, self.min_output_score)
        # mask and association branches on the final boxes (as Mask R-CNN / Track R-CNN at test time);
        # the second box-head pass only where its output is read (C4's conv5 map, RoI vectors)
        if self.mask_roi_pool is None or not self.mask_source:
            det_repr, det_map = self._box_features(features, boxes, image_shapes)
        else:
            det_repr, det_map = box_repr.new_zeros((0,)), box_repr.new_zeros((0,))
        mask_features = self._mask_features(features, boxes, image_shapes, det_map, images)
        mask_logits = self._mask_logits(mask_features)
        # the association vectors pool the mask features with the probabilities at their size
        pool_probs = maskrcnn_inference(mask_logits, labels)
        embeddings = self._embed(det_repr, mask_features, torch.cat(pool_probs))
        mask_probs = pool_probs
        if self.mask_refine is not None:
            mask_probs = maskrcnn_inference(self._refined(mask_logits, images, boxes), labels)
        counts = [b.shape[0] for b in boxes]
        per_image = embeddings.split(counts, dim=0)
        for i in range(len(boxes)):
            result.append(
                {
                    "boxes": boxes[i],
                    "labels": labels[i],
                    "scores": scores[i],
                    "masks": mask_probs[i],
                    "embeddings": per_image[i],
                }
            )
        return result, losses
