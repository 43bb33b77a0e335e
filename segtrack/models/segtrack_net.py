"""SegTrackNet: the skeleton of the paper's model (Fig. 1), one stage per line.

    window [T,3,H,W] -> transform -> backbone (ResNet[+PONO], C4 or FPN) -> temporal module
      -> RPN -> RoI heads (class + box, mask, association) -> per-frame detections

Contract (docs/architecture.md, "Network"):
- `forward(images [T,3,H,W] float in [0,1], targets=None) -> (losses, detections)`.
  Training: the six unweighted losses, detections `[]`. Eval: `{}`, one dict per frame with
  boxes [N,4] (x1y1x2y2, input pixels), labels [N] int64, scores [N], masks [N,1,H,W]
  probabilities at the input size, embeddings [N,D]. Detections scoring below
  `roi_heads.min_output_score` (an attribute, default 0.0: none) are left out before the mask
  and association heads and the paste (a caller sets it to its tracker's lowest threshold).
- `stream(images, state, keep) -> (detections, state')` (eval only, TorchScript-exported):
  `state` is the temporal state entering frame 0 (`[]` = zeros), `state'` the state after the
  first `keep` frames.
"""

from typing import Dict, List, Optional, Tuple

import torch
from torch import Tensor, nn

from segtrack.models.transform import SegTrackTransform

LOSS_KEYS = (
    "loss_objectness",
    "loss_rpn_box_reg",
    "loss_classifier",
    "loss_box_reg",
    "loss_mask",
    "loss_association",
)


class SegTrackNet(nn.Module):
    """Parts are injected (see `segtrack.models.build_model`); the class only wires them."""

    def __init__(
        self,
        transform: SegTrackTransform,
        backbone: nn.Module,
        temporal: nn.Module,
        rpn: nn.Module,
        roi_heads: nn.Module,
        num_classes: int,
        embedding_dim: int,
        level_names: List[str],
        state_per_level: int,
    ) -> None:
        super().__init__()
        self.transform = transform
        self.backbone = backbone
        self.temporal = temporal
        self.rpn = rpn
        self.roi_heads = roi_heads
        self.num_classes = num_classes
        self.embedding_dim = embedding_dim
        # the temporal module runs on every feature level (C4: one; FPN: P2..P6, shared weights)
        self.level_names = level_names
        self.state_per_level = state_per_level

    def forward(
        self, images: Tensor, targets: Optional[List[Dict[str, Tensor]]] = None
    ) -> Tuple[Dict[str, Tensor], List[Dict[str, Tensor]]]:
        self._check_images(images)
        if self.training:
            if targets is None:
                raise ValueError("SegTrackNet: targets are required in training mode (one dict per frame)")
            self._check_targets(images, targets)
        losses, detections, _ = self._run(images, targets, [], images.shape[0])
        return losses, detections

    @torch.jit.export
    def stream(self, images: Tensor, state: List[Tensor], keep: int) -> Tuple[List[Dict[str, Tensor]], List[Tensor]]:
        """Detections for all T frames and the temporal state after the first `keep` frames."""
        if self.training:
            raise RuntimeError("SegTrackNet.stream runs in eval mode only (call model.eval())")
        self._check_images(images)
        if keep < 0 or keep > images.shape[0]:
            raise ValueError(f"SegTrackNet.stream: keep={keep} must lie in 0..T={images.shape[0]}")
        expected = self.state_per_level * len(self.level_names)
        if len(state) != 0 and len(state) != expected:
            raise ValueError(
                f"SegTrackNet.stream: state has {len(state)} tensors; this model expects 0 or {expected}"
            )
        _, detections, new_state = self._run(images, None, state, keep)
        return detections, new_state

    def _run(
        self, images: Tensor, targets: Optional[List[Dict[str, Tensor]]], state: List[Tensor], keep: int
    ) -> Tuple[Dict[str, Tensor], List[Dict[str, Tensor]], List[Tensor]]:
        original_size = (images.shape[-2], images.shape[-1])
        image_list, targets = self.transform(images, targets)
        features = self.backbone(image_list.tensors)
        features, new_state = self._temporal(features, state, keep)
        proposals, rpn_losses = self.rpn(image_list, features, targets)
        # the frames' pixels go to the heads beside the features (a mask detail/refine head reads them)
        detections, head_losses = self.roi_heads(
            features, proposals, image_list.image_sizes, targets, image_list.tensors
        )
        losses: Dict[str, Tensor] = {}
        if self.training:
            losses.update(rpn_losses)
            losses.update(head_losses)
            return losses, [], new_state
        return losses, self.transform.postprocess(detections, image_list.image_sizes, original_size), new_state

    def _temporal(
        self, features: Dict[str, Tensor], state: List[Tensor], keep: int
    ) -> Tuple[Dict[str, Tensor], List[Tensor]]:
        out: Dict[str, Tensor] = {}
        new_state: List[Tensor] = []
        k = self.state_per_level
        for i, name in enumerate(self.level_names):
            level_state: List[Tensor] = [] if len(state) == 0 else state[i * k : (i + 1) * k]
            y, s = self.temporal(features[name], level_state, keep)
            out[name] = y
            new_state.extend(s)
        return out, new_state

    def _check_images(self, images: Tensor) -> None:
        if images.dim() != 4 or images.shape[1] != 3:
            raise ValueError(
                f"SegTrackNet: images must be one window [T, 3, H, W]; got shape {list(images.shape)}"
            )
        if not images.is_floating_point():
            raise ValueError(f"SegTrackNet: images must be float in [0, 1]; got dtype {images.dtype}")
        if images.shape[0] < 1 or images.shape[2] < 1 or images.shape[3] < 1:
            raise ValueError(f"SegTrackNet: empty window, shape {list(images.shape)}")

    @torch.jit.unused
    def _check_targets(self, images: Tensor, targets: List[Dict[str, Tensor]]) -> None:
        """Training-time input check (eager only: a scripted model is for inference).

        Every frame: boxes Float[N,4] inside the image, labels Int64[N] in 1..num_classes-1,
        masks UInt8[N,H,W], track_ids Int64[N], optional ignore_mask UInt8[H,W] (H, W of the images)."""
        num_frames, height, width = images.shape[0], images.shape[2], images.shape[3]
        if len(targets) != num_frames:
            raise ValueError(f"SegTrackNet: {len(targets)} target dicts for a window of {num_frames} frames")
        for i, t in enumerate(targets):
            for key in ("boxes", "labels", "masks", "track_ids"):
                if key not in t:
                    raise ValueError(f"SegTrackNet: targets[{i}] lacks {key!r} (needs boxes, labels, masks, track_ids)")
            boxes, labels, masks, ids = t["boxes"], t["labels"], t["masks"], t["track_ids"]
            n = boxes.shape[0]
            if boxes.dim() != 2 or boxes.shape[1] != 4 or not boxes.is_floating_point():
                raise ValueError(
                    f"SegTrackNet: targets[{i}]['boxes'] must be Float[N, 4]; got {list(boxes.shape)} {boxes.dtype}"
                )
            if labels.dim() != 1 or labels.shape[0] != n or labels.dtype != torch.int64:
                raise ValueError(
                    f"SegTrackNet: targets[{i}]['labels'] must be Int64[{n}]; got {list(labels.shape)} {labels.dtype}"
                )
            if ids.dim() != 1 or ids.shape[0] != n:
                raise ValueError(f"SegTrackNet: targets[{i}]['track_ids'] must have {n} entries; got {list(ids.shape)}")
            if masks.dim() != 3 or masks.shape[0] != n:
                raise ValueError(f"SegTrackNet: targets[{i}]['masks'] must be [{n}, H, W]; got {list(masks.shape)}")
            if masks.shape[1] != height or masks.shape[2] != width:
                raise ValueError(
                    f"SegTrackNet: targets[{i}]['masks'] are {masks.shape[1]}x{masks.shape[2]} but the frames are "
                    f"{height}x{width} (all frames of a window and their targets must share one size)"
                )
            if "ignore_mask" in t:
                ign = t["ignore_mask"]
                if ign.dim() != 2 or ign.shape[0] != height or ign.shape[1] != width:
                    raise ValueError(
                        f"SegTrackNet: targets[{i}]['ignore_mask'] must be [{height}, {width}]; got {list(ign.shape)}"
                    )
            if n > 0:
                if bool(((labels < 1) | (labels >= self.num_classes)).any()):
                    raise ValueError(
                        f"SegTrackNet: targets[{i}]['labels'] must lie in 1..{self.num_classes - 1} "
                        f"(0 is background, ignore regions go in ignore_mask); got {labels.tolist()}"
                    )
                tol = 1e-3
                outside = (boxes[:, 0] < -tol) | (boxes[:, 1] < -tol) | (boxes[:, 2] > width + tol) | (
                    boxes[:, 3] > height + tol
                )
                degenerate = (boxes[:, 2] <= boxes[:, 0]) | (boxes[:, 3] <= boxes[:, 1])
                bad = torch.where(outside | degenerate)[0]
                if bad.numel() > 0:
                    j = int(bad[0])
                    raise ValueError(
                        f"SegTrackNet: targets[{i}]['boxes'][{j}] = {boxes[j].tolist()} is not a box with "
                        f"0 <= x1 < x2 <= {width} and 0 <= y1 < y2 <= {height}"
                    )

    @torch.jit.unused
    def fix_workload(self, num_rois: int, num_detections: int) -> None:
        """Benchmark mode: exactly `num_rois` proposals per frame and `num_detections` detections.

        Untrained weights would otherwise change the work (scores decide how many boxes survive):
        no RPN/box NMS suppression, no score threshold, fixed top-n; and the box-delta layers of the
        RPN and the box head are zeroed (proposals = anchors, boxes = proposals), because untrained
        deltas can push boxes out of the image, where they are dropped as empty. The arithmetic is
        unchanged (dense layers cost the same for any value). Not for real inference.
        """
        rpn = self.rpn
        with torch.no_grad():
            rpn.head.bbox_pred.weight.zero_()
            rpn.head.bbox_pred.bias.zero_()
            self.roi_heads.box_predictor.bbox_pred.weight.zero_()
            self.roi_heads.box_predictor.bbox_pred.bias.zero_()
        rpn._pre_nms_top_n = {"training": num_rois, "testing": num_rois}
        rpn._post_nms_top_n = {"training": num_rois, "testing": num_rois}
        rpn.nms_thresh = 1.0
        rpn.score_thresh = 0.0
        heads = self.roi_heads
        heads.score_thresh = -1.0
        heads.nms_thresh = 1.0
        heads.detections_per_img = num_detections
