"""Typed network configuration and the nine configurations of the paper's Table 3.

`ModelConfig` reaches only `build_model`; the modules take explicit keyword arguments. It is
stored in checkpoints as `to_dict()` (plain types only) and rebuilt with `from_dict`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Optional

BACKBONE_DEPTHS = (18, 34, 50, 101)
NORMS = ("frozen_bn", "bn", "group")
PONO_MODES = ("shortcut", "concat")
LAYOUTS = ("c4", "fpn")
TEMPORAL_KINDS = ("none", "conv3d", "lstm", "bilstm")
ASSOCIATION_SOURCES = ("roi", "mask")
# Keys older checkpoints store that no longer configure the network (read and ignored by from_dict).
LEGACY_KEYS = ("backbone_weights",)


@dataclass
class ModelConfig:
    """Every choice of the network. Defaults = Track R-CNN (Table 3, configuration 1) at full size."""

    # --- classes: 0 background, 1 car, 2 pedestrian (segtrack.data.CAR / PEDESTRIAN)
    num_classes: int = 3

    # --- backbone
    backbone_depth: int = 101  # 18/34 use basic blocks, 50/101 bottlenecks
    base_width: int = 64  # channels of the stem and of layer1's blocks; 64 = torchvision/ImageNet
    norm: str = "frozen_bn"  # frozen_bn (Track R-CNN, pretrained), bn, group (from scratch, small batches)
    group_norm_groups: int = 8  # groups of GroupNorm (norm="group"); reduced where channels < groups
    pono_stages: list[int] = field(default_factory=list)  # ResNet stages 1..4 using the residual PONO block
    pono_mode: str = "shortcut"  # shortcut: y = gain*F(x_tilde) + x (see resnet.py); concat: F([x_tilde, mu, sigma]) + x
    # last norm of every residual branch starts at zero, so each block starts as the identity (Goyal
    # et al.): bounded activations without pretrained weights (bn/group from scratch; benchmarks)
    zero_init_residual: bool = False
    layout: str = "c4"  # c4: Track R-CNN (RPN on conv4, RoIs through conv5); fpn: FPN over conv2..5
    fpn_channels: int = 256

    # --- temporal module over the window's time axis, applied to the backbone features
    temporal: str = "conv3d"  # none / conv3d / lstm / bilstm
    temporal_layers: int = 2  # conv3d: number of separable 3D convs; lstm: stacked cells (1 or 2)
    temporal_hidden: int = 128  # ConvLSTM hidden channels (kept below C4's 1024 to stay cheap)
    temporal_weight: float = 1.0  # lstm/bilstm: features = x + w * temporal(x) (Table 3: 0.05 / 0.8)
    # Frames two consecutive streaming windows share (inference, validation, export). None = the
    # temporal module's rule (pipeline.default_keep: bilstm T/2, conv3d 2*layers, else 0); a frame
    # in an overlap passes the network twice, so 0 halves a bilstm's cost per frame.
    stream_overlap: Optional[int] = None

    # --- association vectors
    association_source: str = "roi"  # roi: from box-head RoI features; mask: mask-weighted mask features
    embedding_dim: int = 128
    triplet_margin: float = 0.2

    # --- transform (the data layer already resizes; None keeps the input size)
    min_size: Optional[int] = None
    max_size: Optional[int] = None
    size_divisible: int = 32

    # --- anchors / RPN (small images need small anchors)
    anchor_sizes: list[int] = field(default_factory=lambda: [32, 64, 128, 256, 512])
    anchor_ratios: list[float] = field(default_factory=lambda: [0.5, 1.0, 2.0])
    rpn_fg_iou_thresh: float = 0.7
    rpn_bg_iou_thresh: float = 0.3
    rpn_batch_size_per_image: int = 256
    rpn_positive_fraction: float = 0.5
    rpn_pre_nms_top_n_train: int = 2000
    rpn_pre_nms_top_n_test: int = 1000
    rpn_post_nms_top_n_train: int = 2000
    rpn_post_nms_top_n_test: int = 1000
    rpn_nms_thresh: float = 0.7

    # --- RoI heads
    box_fg_iou_thresh: float = 0.5
    box_bg_iou_thresh: float = 0.5
    box_batch_size_per_image: int = 64  # Track R-CNN samples 64 RoIs per image
    box_positive_fraction: float = 0.25
    # FPN layout: width of the box head's two fully connected layers (torchvision/Detectron2: 1024)
    fpn_box_head_dim: int = 1024
    mask_head_channels: int = 256
    # At most this many foreground RoIs per frame train the mask and association heads (a random
    # subset, spread evenly over the frame's gt objects); 0 = all of them (Mask R-CNN). On a CPU the
    # mask branch's cost grows with the positives.
    mask_rois_per_image: int = 0
    # The mask head also sees the frame's pixels (MaskDetailHead): a 28x28 RoIAlign of the input
    # image is fused with the 28x28 mask features by two 3x3 convs, so mask edges can follow the
    # object's edges below the finest feature stride. Off in Track R-CNN; the demo turns it on.
    mask_image_detail: bool = False
    # Side of the predicted masks: 28 (Mask R-CNN) or 56 (MaskRefineHead: the 28x28 logits
    # upsampled 2x and corrected by two small convs that see a 56x56 RoIAlign of the pixels, so a
    # 50-px-wide car's mask gets a cell per pixel instead of one per 1.8 px).
    mask_resolution: int = 28
    box_score_thresh: float = 0.05
    box_nms_thresh: float = 0.5
    detections_per_img: int = 100

    # --- ignore regions: an anchor/RoI lying more than this fraction inside the ignore mask is no negative
    ignore_overlap: float = 0.5

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ValueError naming the field and the accepted values."""

        def choice(name: str, value: Any, allowed: tuple) -> None:
            if value not in allowed:
                raise ValueError(f"ModelConfig.{name} = {value!r}; expected one of {list(allowed)}")

        choice("backbone_depth", self.backbone_depth, BACKBONE_DEPTHS)
        choice("norm", self.norm, NORMS)
        choice("pono_mode", self.pono_mode, PONO_MODES)
        choice("layout", self.layout, LAYOUTS)
        choice("temporal", self.temporal, TEMPORAL_KINDS)
        choice("association_source", self.association_source, ASSOCIATION_SOURCES)
        self.pono_stages = [int(s) for s in self.pono_stages]
        bad = [s for s in self.pono_stages if s not in (1, 2, 3, 4)]
        if bad:
            raise ValueError(f"ModelConfig.pono_stages = {self.pono_stages}; stages are 1..4, got {bad}")
        positive = {
            "num_classes": self.num_classes - 1,
            "base_width": self.base_width,
            "embedding_dim": self.embedding_dim,
            "temporal_hidden": self.temporal_hidden,
            "size_divisible": self.size_divisible,
            "detections_per_img": self.detections_per_img,
            "box_batch_size_per_image": self.box_batch_size_per_image,
            "fpn_box_head_dim": self.fpn_box_head_dim,
            "rpn_batch_size_per_image": self.rpn_batch_size_per_image,
        }
        for name, value in positive.items():
            if value < 1:
                raise ValueError(f"ModelConfig.{name} must be >= 1 (num_classes >= 2), got {getattr(self, name)}")
        if self.temporal == "lstm" and self.temporal_layers not in (1, 2):
            raise ValueError(f"ModelConfig.temporal_layers = {self.temporal_layers}; lstm stacks 1 or 2 cells")
        if self.temporal == "conv3d" and self.temporal_layers < 1:
            raise ValueError(f"ModelConfig.temporal_layers = {self.temporal_layers}; conv3d needs >= 1 layer")
        if not self.anchor_sizes or not self.anchor_ratios:
            raise ValueError("ModelConfig.anchor_sizes and anchor_ratios must be non-empty")
        if self.layout == "fpn" and len(self.anchor_sizes) != 5:
            raise ValueError(
                f"ModelConfig.anchor_sizes has {len(self.anchor_sizes)} sizes; the fpn layout needs one per "
                "level (5: P2..P6)"
            )
        if (self.min_size is None) != (self.max_size is None):
            raise ValueError("ModelConfig.min_size and max_size must both be set or both be None")
        if self.mask_resolution not in (28, 56):
            raise ValueError(f"ModelConfig.mask_resolution = {self.mask_resolution}; expected 28 or 56")
        if self.stream_overlap is not None and (isinstance(self.stream_overlap, bool) or int(self.stream_overlap) < 0):
            raise ValueError(f"ModelConfig.stream_overlap = {self.stream_overlap!r}; expected None or frames >= 0")
        if self.mask_rois_per_image < 0:
            raise ValueError(f"ModelConfig.mask_rois_per_image = {self.mask_rois_per_image}; expected >= 0 (0 = all)")
        if not 0.0 < self.ignore_overlap <= 1.0:
            raise ValueError(f"ModelConfig.ignore_overlap = {self.ignore_overlap}; expected a fraction in (0, 1]")

    def to_dict(self) -> dict[str, Any]:
        """Plain types only (lists, numbers, strings, None): safe for `torch.load(weights_only=True)`."""
        out = dataclasses.asdict(self)
        for key, value in out.items():
            if isinstance(value, tuple):
                out[key] = list(value)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "ModelConfig":
        """Inverse of `to_dict`; unknown keys raise ValueError (a typo must not pass silently)."""
        if not isinstance(data, dict):
            raise ValueError(f"ModelConfig.from_dict expects a dict, got {type(data).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        # Checkpoints written while the config named a pretrained file carry it; their state dict
        # already holds the weights, so the name is dropped (pretrained weights are a training
        # start: SegTrackModule(pretrained_backbone=...)).
        data = {k: v for k, v in data.items() if k not in LEGACY_KEYS}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"ModelConfig: unknown keys {unknown}; known keys are {sorted(known)}")
        return cls(**data)

    def replace(self, **changes: Any) -> "ModelConfig":
        """A copy with some fields changed (validated)."""
        return ModelConfig.from_dict({**self.to_dict(), **changes})


# The paper's "+" means "the backbone is integrated with PONO features in each module": all four stages.
_PONO_ALL = [1, 2, 3, 4]


def _table3() -> dict[str, ModelConfig]:
    base = ModelConfig()
    # The paper's family (cfg2..cfg9) uses FPN heads: a 2-fc box head on 7x7 RoIs instead of
    # conv5 on every 14x14 RoI, which is what made Track R-CNN slow (conv5 on 1,000 proposals
    # costs about 10x a whole ResNet-50 at 375x1242, bench/stage_profile.py).
    fpn = base.replace(backbone_depth=50, layout="fpn")
    # A ConvLSTM on every FPN level (P2 is a stride-4 map) with 128 hidden channels would cost twice
    # the backbone; 32 keeps Track R-CNN's hidden/feature ratio of 1/8 (128 of C4's 1024 -> 32 of 256).
    lstm = {"temporal_hidden": 32}
    # Bi-ConvLSTM windows stream without overlap: each frame passes the network once (the
    # forward state carries the past; measured on the demo: no sMOTSA lost, docs/speed.md).
    bilstm = {**lstm, "temporal": "bilstm", "temporal_layers": 1, "stream_overlap": 0}
    return {
        # Track R-CNN as its paper built it: ResNet-101, C4 (conv5 on every RoI), 2x depthwise-
        # separable 3D conv, association from RoI features
        "cfg1": base.replace(backbone_depth=101, temporal="conv3d", temporal_layers=2),
        "cfg2": fpn.replace(temporal="conv3d", temporal_layers=2),
        "cfg3": fpn.replace(pono_stages=_PONO_ALL, temporal="conv3d", temporal_layers=2),
        "cfg4": fpn.replace(temporal="lstm", temporal_layers=1, **lstm),
        "cfg5": fpn.replace(temporal="lstm", temporal_layers=2, **lstm),
        "cfg6": fpn.replace(temporal_weight=0.05, **bilstm),
        "cfg7": fpn.replace(pono_stages=_PONO_ALL, temporal_weight=0.05, **bilstm),
        "cfg8": fpn.replace(pono_stages=_PONO_ALL, temporal_weight=0.8, **bilstm),
        # the paper's model: ResNet-50+PONO, Bi-ConvLSTM w=0.8, association vectors from the mask
        "cfg9": fpn.replace(pono_stages=_PONO_ALL, temporal_weight=0.8, association_source="mask", **bilstm),
    }


TABLE3_CONFIGS: dict[str, ModelConfig] = _table3()
