"""Positional normalisation (PONO, the paper's Eq. 1) and the moment shortcut of the residual PONO block.

PONO normalises every spatial position over the channel axis. Its moments (mean, std) are
single-channel maps with the structure of the input ("outline encoding"); the residual PONO
block (`segtrack.models.resnet`) feeds the normalised tensor to its conv branch and re-injects
the moments at the branch output (`moment_shortcut`), as ../shared/DESIGN.md reads Fig. 2.
No affine parameters: KITTI image sizes vary, so per-position parameters cannot exist.
"""

from typing import Tuple

import torch
from torch import Tensor, nn

PONO_EPS = 1e-5


def pono(x: Tensor, eps: float = PONO_EPS) -> Tuple[Tensor, Tensor, Tensor]:
    """Normalise over channels at every position.

    x: [B, C, H, W] -> (x_hat [B, C, H, W], mu [B, 1, H, W], sigma [B, 1, H, W]) with
    mu = mean over C, sigma = sqrt(biased variance over C + eps), x_hat = (x - mu) / sigma.
    """
    torch._assert(x.dim() == 4, "pono expects a [B, C, H, W] tensor")
    if x.numel() == 0:  # no RoIs (an image without detections): var() of nothing would warn
        return x, x[:, :1], x[:, :1]
    mu = x.mean(dim=1, keepdim=True)
    centred = x - mu
    # the biased variance as a mean of squares: 2.3x faster than Tensor.var over the channel axis
    # on the CPU (forward + backward, demo feature sizes), equal to float rounding
    sigma = ((centred * centred).mean(dim=1, keepdim=True) + eps).sqrt()
    return centred / sigma, mu, sigma


def moment_shortcut(y: Tensor, mu: Tensor, sigma: Tensor, stride: int = 1) -> Tensor:
    """Re-inject PONO moments: `sigma * y + mu`, moments subsampled to y's resolution.

    y: [B, C', H', W'] branch output; mu, sigma: [B, 1, H, W] moments of the branch input;
    stride: the branch's spatial stride. A strided branch samples every s-th input position (the
    stride sits on a conv whose output position i is centred on input s*i), so the moments are
    taken at the same positions: H' = ceil(H / s).
    For an identity branch `moment_shortcut(pono(x)[0], mu, sigma) == x` exactly (up to float).
    """
    if stride > 1:
        mu = mu[:, :, ::stride, ::stride]
        sigma = sigma[:, :, ::stride, ::stride]
    torch._assert(
        mu.shape[2] == y.shape[2] and mu.shape[3] == y.shape[3],
        "moment_shortcut: moments and branch output differ in size (wrong stride?)",
    )
    return sigma * y + mu


class PONO(nn.Module):
    """Module form of `pono` (no parameters): x [B,C,H,W] -> (x_hat, mu [B,1,H,W], sigma [B,1,H,W])."""

    def __init__(self, eps: float = PONO_EPS) -> None:
        super().__init__()
        self.eps = eps

    def forward(self, x: Tensor) -> Tuple[Tensor, Tensor, Tensor]:
        return pono(x, self.eps)
