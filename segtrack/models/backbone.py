"""Backbone layouts: Track R-CNN's C4 layout (Table 3 cfg1) and FPN (cfg2-cfg9, the demo).

C4: stem..layer3 (conv4, stride 16) feed the temporal module and the RPN; layer4 (conv5) runs on
each 14x14 RoI (`Res5Head`), Mask R-CNN's "ResNet-C4" head as Track R-CNN uses it.
FPN: the whole ResNet plus torchvision's FeaturePyramidNetwork (P2..P5 and a max-pooled P6).
Both return `Dict[str, Tensor]` keyed "0", "1", ... (torchvision's RPN/RoIAlign convention).
"""

from collections import OrderedDict
from typing import Dict, List

from torch import Tensor, nn
from torchvision.ops.feature_pyramid_network import FeaturePyramidNetwork, LastLevelMaxPool

from segtrack.models.resnet import ResNet


class C4Backbone(nn.Module):
    """x [T,3,H,W] (normalised, padded to a multiple of 16) -> {"0": C4 [T, out_channels, H/16, W/16]}."""

    def __init__(self, resnet: ResNet) -> None:
        super().__init__()
        # the same module objects as `resnet`, so torchvision names stay valid inside `body`
        self.body = nn.ModuleDict(
            OrderedDict(
                conv1=resnet.conv1,
                bn1=resnet.bn1,
                relu=resnet.relu,
                maxpool=resnet.maxpool,
                layer1=resnet.layer1,
                layer2=resnet.layer2,
                layer3=resnet.layer3,
            )
        )
        self.out_channels: int = resnet.out_channels[2]
        self.level_names: List[str] = ["0"]
        self.strides: List[int] = [16]  # input pixels per feature cell, per level

    def forward(self, x: Tensor) -> Dict[str, Tensor]:
        b = self.body
        x = b["maxpool"](b["relu"](b["bn1"](b["conv1"](x))))
        x = b["layer3"](b["layer2"](b["layer1"](x)))
        return {"0": x}

    def resnet_parts(self) -> Dict[str, nn.Module]:
        return {name: self.body[name] for name in ("conv1", "bn1", "layer1", "layer2", "layer3")}


class Res5Head(nn.Module):
    """Conv5 on RoIs: x [R, C4, 14, 14] -> [R, C5, 7, 7] (stride 2 in its first block)."""

    def __init__(self, resnet: ResNet) -> None:
        super().__init__()
        self.layer4 = resnet.layer4
        self.out_channels: int = resnet.out_channels[3]

    def forward(self, x: Tensor) -> Tensor:
        return self.layer4(x)


class FPNBackbone(nn.Module):
    """x [T,3,H,W] (padded to a multiple of 32) -> {"0": P2 (s4), "1": P3, "2": P4, "3": P5, "pool": P6}.

    Every level has `out_channels` channels.
    """

    def __init__(self, resnet: ResNet, out_channels: int = 256) -> None:
        super().__init__()
        self.body = resnet
        self.fpn = FeaturePyramidNetwork(resnet.out_channels, out_channels, extra_blocks=LastLevelMaxPool())
        self.out_channels: int = out_channels
        self.level_names: List[str] = ["0", "1", "2", "3", "pool"]
        self.strides: List[int] = [4, 8, 16, 32, 64]  # input pixels per feature cell, per level

    def forward(self, x: Tensor) -> Dict[str, Tensor]:
        c = self.body(x)
        return self.fpn({"0": c[0], "1": c[1], "2": c[2], "3": c[3]})

    def resnet_parts(self) -> Dict[str, nn.Module]:
        return {name: getattr(self.body, name) for name in ("conv1", "bn1", "layer1", "layer2", "layer3", "layer4")}
