"""Start a SegTrackNet from pretrained weights: a local file or torchvision's local cache, never downloaded.

A source is one of

- a path to a file read with ``torch.load(..., weights_only=True)`` holding
  (a) a torchvision ImageNet ResNet state dict (``conv1.weight``, ``layer1.0.conv1.weight``, ...,
  ``fc.*`` unused), e.g. ``torchvision.models.resnet50(weights="IMAGENET1K_V2").state_dict()``;
  (b) a torchvision COCO Mask R-CNN state dict (``maskrcnn_resnet50_fpn``: ``backbone.body.*``,
  ``backbone.fpn.*``, ``rpn.head.*``, ``roi_heads.*``; the key names of torchvision's released file,
  ``rpn.head.conv.weight`` and ``mask_fcn1.weight`` among them, are accepted too);
  either wrapped as ``{"state_dict": ...}`` or ``{"model": ...}``, keys optionally ``module.``-prefixed;
- ``torchvision:<Enum>.<member>`` (e.g. ``torchvision:ResNet50_Weights.IMAGENET1K_V2``): the file
  torchvision's enum names, read from torchvision's local cache (``$TORCH_HOME/hub/checkpoints``);
  a file not there is an error that says how to pass a local file instead.

What loads where:

- ResNet weights fill the backbone's ResNet, whichever the layout (in C4 the conv5 stage lives in
  the RoI box head, ``Res5Head``). The ResNet module owns the copy (``resnet.load_resnet_weights``:
  PONO's extra input channels, norm statistics).
- A Mask R-CNN file in the ``fpn`` layout also fills the FPN, the RPN head, the box head (fc6,
  fc7) and the mask head (four 3x3 convs and the deconv). Its class-specific predictors are
  adapted to our classes (background, car, pedestrian = COCO's rows 0, 3 and 1): the class scores
  and mask logits take those rows, and our class-agnostic box regressor starts as the mean of
  COCO's car and person regressors. With other ``num_classes`` the predictors are skipped.
- A Mask R-CNN file in the ``c4`` layout fills the ResNet only: torchvision's RPN and heads read
  256-channel FPN levels, the C4 RPN reads conv4 (1024 channels) and its heads run conv5 on RoIs.

Parts no source holds (temporal module, association head, mask detail/refine heads) keep their
initialisation. Any file that does not fit raises one line naming the file and the key.

The weights then live in the network's state dict: checkpoints never read the source again.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, List, Tuple
from urllib.parse import urlparse

import torch
from torch import Tensor, nn
from torchvision.models import get_weight

from segtrack.data.mots_objects import CAR, PEDESTRIAN
from segtrack.models.resnet import load_resnet_weights

TORCHVISION_PREFIX = "torchvision:"
# Wrappers around a state dict in the files we accept, unwrapped in this order.
_WRAPPERS = ("state_dict", "model")
_MASK_RCNN_BODY = "backbone.body."
# Norm statistics: a file may hold them where our norm layer has none (GroupNorm; FrozenBatchNorm2d
# has no num_batches_tracked).
_STATISTICS = ("running_mean", "running_var", "num_batches_tracked")
# Our class index -> COCO's row in torchvision's 91-way predictors (torchvision's COCO category
# list: 0 __background__, 1 person, 2 bicycle, 3 car, ...).
COCO_ROWS: Dict[int, int] = {0: 0, CAR: 3, PEDESTRIAN: 1}
# (file prefix, network prefix) of the Mask R-CNN parts that the fpn layout takes as they are.
_FPN_PARTS: Tuple[Tuple[str, str], ...] = (
    ("backbone.fpn.", "backbone.fpn."),
    ("rpn.head.", "rpn.head."),
    ("roi_heads.box_head.", "roi_heads.box_head.mlp."),
    ("roi_heads.mask_head.", "roi_heads.mask_head.convs."),
    ("roi_heads.mask_predictor.conv5_mask.", "roi_heads.mask_head.up."),
)
# Key names of torchvision's released Mask R-CNN file (before its modules became
# Conv2dNormActivation blocks) -> today's; torchvision's own modules rename the same way on load.
_LEGACY_KEYS: Tuple[Tuple[re.Pattern[str], str], ...] = (
    (re.compile(r"^(backbone\.fpn\.(?:inner|layer)_blocks\.\d+)\.(weight|bias)$"), r"\1.0.\2"),
    (re.compile(r"^(rpn\.head\.conv)\.(weight|bias)$"), r"\1.0.0.\2"),
)
_LEGACY_MASK_FCN = re.compile(r"^roi_heads\.mask_head\.mask_fcn(\d+)\.(weight|bias)$")


class PretrainedWeightsError(ValueError):
    """A pretrained source that does not fit the network (the message names the file and the key)."""


@dataclass(frozen=True)
class PretrainedLoad:
    """What ``load_pretrained`` copied: tensors per network part, and the file's parts it left out."""

    source: str  # as given (a path or torchvision:<Enum>.<member>)
    path: str  # the file read
    kind: str  # "resnet" or "mask_rcnn"
    loaded: Dict[str, int] = field(default_factory=dict)  # network part -> tensors copied
    skipped: List[str] = field(default_factory=list)  # file parts not used, each with the reason

    @property
    def total(self) -> int:
        return sum(self.loaded.values())

    def summary(self) -> str:
        parts = ", ".join(f"{name} {count}" for name, count in self.loaded.items())
        text = f"pretrained weights {self.path} ({self.kind}): {self.total} tensors loaded ({parts})"
        return text + (f"; not used: {'; '.join(self.skipped)}" if self.skipped else "")


def resolve_source(source: str | os.PathLike) -> Path:
    """The local file a source names; FileNotFoundError (one line) when it is not on this machine."""
    text = os.fspath(source)
    if text.startswith(TORCHVISION_PREFIX):
        return _torchvision_cache_file(text)
    path = Path(text).expanduser()
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} not found (segtrack never downloads weights; save an ImageNet ResNet or COCO Mask R-CNN "
            "state dict there, e.g. torch.save(torchvision.models.resnet50(weights='IMAGENET1K_V2').state_dict(), "
            "path))"
        )
    return path


def _torchvision_cache_file(source: str) -> Path:
    """Where torchvision's ``load_state_dict_from_url`` keeps the weights that ``source`` names."""
    name = source[len(TORCHVISION_PREFIX):]
    try:
        weights = get_weight(name)
    except (ValueError, KeyError, AttributeError) as err:
        raise PretrainedWeightsError(
            f"{source}: not a torchvision weights enum member (expected e.g. "
            f"{TORCHVISION_PREFIX}ResNet50_Weights.IMAGENET1K_V2 or "
            f"{TORCHVISION_PREFIX}MaskRCNN_ResNet50_FPN_Weights.COCO_V1)"
        ) from err
    # the same folder and file name as torch.hub.load_state_dict_from_url(weights.url)
    path = Path(torch.hub.get_dir()) / "checkpoints" / os.path.basename(urlparse(weights.url).path)
    if not path.is_file():
        raise FileNotFoundError(
            f"{source}: {path.name} is not in torchvision's local cache ({path.parent}) and segtrack never "
            f"downloads; pass a local file instead (--model.init_args.pretrained_backbone /path/to/{path.name}, "
            f"fetched from {weights.url})"
        )
    return path


def read_state_dict(path: Path) -> Dict[str, Tensor]:
    """The tensors of a state-dict file (wrappers and a ``module.`` prefix removed)."""
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises pickle/zip/runtime errors of many kinds
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise PretrainedWeightsError(f"{path}: not a state dict (torch.load(weights_only=True) failed: {first})") from err
    for key in _WRAPPERS:
        if isinstance(data, dict) and isinstance(data.get(key), dict):
            data = data[key]
    if not isinstance(data, dict) or not data:
        raise PretrainedWeightsError(f"{path}: not a state dict (expected a dict of tensors, got {type(data).__name__})")
    bad = next((k for k, v in data.items() if not isinstance(v, Tensor)), None)
    if bad is not None:
        raise PretrainedWeightsError(f"{path}: {bad!r} is a {type(data[bad]).__name__}, not a tensor (expected a state dict)")
    if all(str(k).startswith("module.") for k in data):  # saved from DataParallel / DDP
        data = {k[len("module."):]: v for k, v in data.items()}
    return {str(k): v for k, v in data.items()}


def load_pretrained(net: nn.Module, source: str | os.PathLike) -> PretrainedLoad:
    """Copy the weights of ``source`` into ``net`` (a SegTrackNet) as the module docstring says.

    Raises FileNotFoundError when the file is not on this machine and PretrainedWeightsError naming
    the file and the key when it does not fit the network (depth, width, layout, unknown keys).
    """
    path = resolve_source(source)
    state = read_state_dict(path)
    if any(k.startswith(_MASK_RCNN_BODY) for k in state):
        return _load_mask_rcnn(net, os.fspath(source), path, _modern_keys(state))
    if "conv1.weight" in state:
        loaded = _load_resnet(net, {k: v for k, v in state.items() if not k.startswith("fc.")}, str(path))
        skipped = ["fc.* (ImageNet classifier)"] if any(k.startswith("fc.") for k in state) else []
        return PretrainedLoad(os.fspath(source), str(path), "resnet", {"backbone": loaded}, skipped)
    sample = ", ".join(sorted(state)[:3])
    raise PretrainedWeightsError(
        f"{path}: neither a torchvision ResNet state dict (conv1.weight, layer1.*) nor a Mask R-CNN one "
        f"({_MASK_RCNN_BODY}conv1.weight, ...); first keys: {sample}"
    )


def _resnet_parts(net: nn.Module) -> Dict[str, nn.Module]:
    """torchvision ResNet part name -> the module of ``net`` holding it (C4: conv5 is in the box head)."""
    parts: Dict[str, nn.Module] = dict(net.backbone.resnet_parts())
    box_head = net.roi_heads.box_head
    if "layer4" not in parts and hasattr(box_head, "res5"):
        parts["layer4"] = box_head.res5.layer4
    return parts


def _load_resnet(net: nn.Module, state: Dict[str, Tensor], source: str) -> int:
    """Copy a ResNet state dict (torchvision names) into ``net``'s ResNet; every file key must fit."""
    parts = _resnet_parts(net)
    own = {f"{part}.{key}" for part, module in parts.items() for key in module.state_dict()}
    for key in state:
        if key not in own and key.rsplit(".", 1)[-1] not in _STATISTICS:
            raise PretrainedWeightsError(
                f"{source}: {key!r} has no place in the network's ResNet (depth or layout mismatch?)"
            )
    try:
        return load_resnet_weights(parts, state, source)
    except ValueError as err:
        raise PretrainedWeightsError(str(err)) from err


def _modern_keys(state: Dict[str, Tensor]) -> Dict[str, Tensor]:
    out: Dict[str, Tensor] = {}
    for key, value in state.items():
        for pattern, repl in _LEGACY_KEYS:
            key = pattern.sub(repl, key)
        match = _LEGACY_MASK_FCN.match(key)
        if match:
            key = f"roi_heads.mask_head.{int(match.group(1)) - 1}.0.{match.group(2)}"
        out[key] = value
    return out


def _load_mask_rcnn(net: nn.Module, source: str, path: Path, state: Dict[str, Tensor]) -> PretrainedLoad:
    body = {k[len(_MASK_RCNN_BODY):]: v for k, v in state.items() if k.startswith(_MASK_RCNN_BODY)}
    body_source = f"{path} (keys under {_MASK_RCNN_BODY})"
    heads = sorted({_group(k) for k in state if not k.startswith(_MASK_RCNN_BODY)})
    if not hasattr(net.backbone, "fpn"):
        loaded = {"backbone": _load_resnet(net, body, body_source)}
        reason = "the c4 layout has no FPN, and its RPN and heads read conv4/conv5, not 256-channel FPN levels"
        return PretrainedLoad(source, str(path), "mask_rcnn", loaded, [f"{', '.join(heads)} ({reason})"] if heads else [])
    # Plan every head tensor and check it before anything is copied.
    own = net.state_dict()  # tensors sharing the parameters' storage
    plan: Dict[str, Dict[str, Tensor]] = {}  # network part -> (network key -> value)
    used = set(k for k in state if k.startswith(_MASK_RCNN_BODY))
    for file_prefix, net_prefix in _FPN_PARTS:
        values: Dict[str, Tensor] = {}
        for key in own:
            if key.startswith(net_prefix):
                file_key = file_prefix + key[len(net_prefix):]
                if file_key not in state:
                    raise PretrainedWeightsError(f"{path}: missing {file_key!r} (for the network's {key!r})")
                _check_shape(own, key, state[file_key], path, repr(file_key))
                values[key] = state[file_key]
                used.add(file_key)
        plan[net_prefix.rstrip(".")] = values
    skipped: List[str] = []
    predictor_keys = [k for k in state if k.startswith(("roi_heads.box_predictor.", "roi_heads.mask_predictor.mask_fcn"))]
    if int(net.num_classes) == len(COCO_ROWS):
        values = _adapted_predictors(state, path)
        for key, value in values.items():
            _check_shape(own, key, value, path, f"{key!r} (adapted from COCO's rows)")
        plan["predictors"] = values
    else:
        skipped.append(
            f"roi_heads.box_predictor, roi_heads.mask_predictor.mask_fcn_logits (adapted to {len(COCO_ROWS)} "
            f"classes only: background, car, pedestrian; the network has {int(net.num_classes)})"
        )
    used.update(predictor_keys)
    unused = sorted(set(state) - used)
    if unused:
        raise PretrainedWeightsError(
            f"{path}: {unused[0]!r} has no place in the network (expected a maskrcnn_resnet50_fpn state dict)"
        )
    loaded = {"backbone": _load_resnet(net, body, body_source)}
    with torch.no_grad():
        for part, values in plan.items():
            for key, value in values.items():
                own[key].copy_(value)
            loaded[part] = len(values)
    return PretrainedLoad(source, str(path), "mask_rcnn", loaded, skipped)


def _group(key: str) -> str:
    """``rpn.head.conv.0.0.weight`` -> ``rpn.head``: the part a key belongs to, for messages."""
    return ".".join(key.split(".")[:2])


def _check_shape(own: Dict[str, Tensor], net_key: str, value: Tensor, path: Path, what: str) -> None:
    target = own[net_key]
    if value.shape != target.shape:
        raise PretrainedWeightsError(
            f"{path}: {what} has shape {list(value.shape)}, the network's {net_key!r} has {list(target.shape)} "
            "(Mask R-CNN heads need fpn_channels 256, fpn_box_head_dim 1024, mask_head_channels 256, 3 anchor ratios)"
        )


def _adapted_predictors(state: Dict[str, Tensor], path: Path) -> Dict[str, Tensor]:
    """Our class-row predictors from COCO's 91-way ones (see the module docstring)."""
    rows = [COCO_ROWS[c] for c in sorted(COCO_ROWS)]

    def take(key: str, per_row: int, fn: Callable[[Tensor], Tensor]) -> Tensor:
        if key not in state:
            raise PretrainedWeightsError(f"{path}: missing {key!r}")
        value = state[key]
        if value.dim() == 0 or value.shape[0] % per_row or value.shape[0] // per_row <= max(rows):
            raise PretrainedWeightsError(
                f"{path}: {key!r} has {value.shape[0] if value.dim() else 0} rows; expected {per_row} per COCO class (91)"
            )
        return fn(value)

    def box_mean(v: Tensor) -> Tensor:  # the mean of the car and person regressors, 4 rows each
        per_class = v.reshape(v.shape[0] // 4, 4, *v.shape[1:])
        return per_class[[COCO_ROWS[CAR], COCO_ROWS[PEDESTRIAN]]].mean(dim=0)

    out: Dict[str, Tensor] = {}
    for param in ("weight", "bias"):
        out[f"roi_heads.box_predictor.cls_score.{param}"] = take(f"roi_heads.box_predictor.cls_score.{param}", 1, lambda v: v[rows])
        out[f"roi_heads.box_predictor.bbox_pred.{param}"] = take(f"roi_heads.box_predictor.bbox_pred.{param}", 4, box_mean)
        out[f"roi_heads.mask_predictor.{param}"] = take(f"roi_heads.mask_predictor.mask_fcn_logits.{param}", 1, lambda v: v[rows])
    return out
