"""Start the backbone from a local ImageNet ResNet or COCO Mask R-CNN state dict (never downloaded).

Accepted files (``torch.load(..., weights_only=True)``):

- a torchvision ResNet state dict (``conv1.weight``, ``layer1.0.conv1.weight``, ..., ``fc.*``);
- a torchvision Mask R-CNN state dict (``backbone.body.conv1.weight``, ...): its ResNet part is
  used (the FPN, RPN and RoI heads of torchvision's FPN model do not fit the C4 layout);
- either wrapped as ``{"state_dict": ...}`` or ``{"model": ...}``, keys optionally ``module.``-prefixed.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

# Prefixes under which a ResNet's own keys appear in the files we accept, most specific first.
_RESNET_PREFIXES = ("module.backbone.body.", "backbone.body.", "module.")


def resnet_state_dict(data: Any, source: str) -> dict[str, torch.Tensor]:
    """The torchvision-ResNet-named tensors of a loaded checkpoint / state dict."""
    for key in ("state_dict", "model"):
        if isinstance(data, dict) and isinstance(data.get(key), dict):
            data = data[key]
    if not isinstance(data, dict) or not data or not all(isinstance(v, torch.Tensor) for v in data.values()):
        raise ValueError(f"model.init_args.pretrained_backbone: {source} is not a state dict of tensors")
    for prefix in _RESNET_PREFIXES:
        if any(k.startswith(prefix + "conv1.") for k in data):
            return {k[len(prefix):]: v for k, v in data.items() if k.startswith(prefix) and not k.startswith(prefix + "fc.")}
    if "conv1.weight" in data:
        return {k: v for k, v in data.items() if not k.startswith("fc.")}
    sample = ", ".join(sorted(data)[:3])
    raise ValueError(
        f"model.init_args.pretrained_backbone: {source} holds neither ResNet keys (conv1.weight, layer1.*) nor "
        f"Mask R-CNN keys (backbone.body.conv1.weight, ...); first keys: {sample}"
    )


def load_pretrained_backbone(net: Any, path: str | os.PathLike) -> int:
    """Copy the ResNet weights of ``path`` into ``net``'s backbone (and its conv5 RoI head).

    Returns the number of tensors copied. Raises ``FileNotFoundError`` when ``path`` is missing and
    ``ValueError`` naming the key when the file does not fit the network (depth, width, layout).
    """
    from segtrack.models.resnet import load_resnet_weights

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"model.init_args.pretrained_backbone: {path} not found (segtrack never downloads weights; save an "
            "ImageNet ResNet or COCO Mask R-CNN state dict there, e.g. torchvision.models.resnet50("
            "weights='IMAGENET1K_V1').state_dict())"
        )
    data = torch.load(path, map_location="cpu", weights_only=True)
    state = resnet_state_dict(data, str(path))
    parts = dict(net.backbone.resnet_parts())
    box_head = net.roi_heads.box_head
    if "layer4" not in parts and hasattr(box_head, "res5"):
        parts["layer4"] = box_head.res5.layer4
    return load_resnet_weights(parts, state, str(path))
