"""The module that `segtrack export` scripts: a checked, streaming front of :class:`SegTrackNet`.

Signature of the exported TorchScript module (``torch.jit.load("model.pt")``)::

    forward(frames: Tensor, state: List[Tensor], keep: int)
        -> Tuple[List[Dict[str, Tensor]], List[Tensor]]

- ``frames``: one window ``[T, 3, H, W]`` of RGB frames, ``uint8`` in 0..255 or floating point in
  0..1, on any device (moved to the model's). ``1 <= T <= max_window``. When the export fixed an
  input size, ``(H, W)`` must equal it. ImageNet normalisation happens inside; do not normalise.
- ``state``: the temporal state entering frame 0 of the window: ``[]`` for the first window of a
  video (zeros), afterwards the ``state`` returned by the previous call. Opaque to the caller;
  ``num_state`` tensors (0 for modules without recurrence).
- ``keep``: ``0 <= keep <= T``; the returned state is the state after the first ``keep`` frames,
  so the next window must start ``keep`` frames after this one.
- Returns ``(detections, new_state)``: one dict per frame of the window with ``boxes``
  float32 ``[N, 4]`` (x1, y1, x2, y2 in input pixels), ``labels`` int64 ``[N]`` (1 car,
  2 pedestrian), ``scores`` float32 ``[N]``, ``masks`` float32 ``[N, 1, H, W]`` (probabilities at
  the input size; threshold 0.5), ``embeddings`` float32 ``[N, D]`` (``D`` = 128 by default).
  Float outputs are float32 even for a ``--half`` export.

``stream`` is the same method under the name :class:`SegTrackNet` uses, so the exported module
drops into :func:`segtrack.inference.track_source` in place of the network. Attributes readable
on the loaded module: ``max_window``, ``height``, ``width`` (0 = any size), ``num_state``,
``embedding_dim``.

Bad input raises ``RuntimeError`` (``torch.jit.Error`` once scripted) whose message starts with
``segtrack exported model:`` and says what was expected, before any layer runs.
"""

from typing import Dict, List, Tuple

import torch
from torch import Tensor, nn

# Float frames a little outside [0, 1] (resampling noise) are accepted; 0..255 floats are not.
RANGE_TOLERANCE = 1e-3


class DeployedSegTrack(nn.Module):
    """Wraps a :class:`segtrack.models.SegTrackNet` (in eval mode) for ``torch.jit.script``.

    Args:
        net: the network; its dtype/device at scripting time are the export's (``.half()`` for
            fp16). The wrapper keeps a zero-size buffer that follows ``.to()`` / ``.half()``, so
            input frames are converted to whatever the network holds.
        max_window: the longest window ``T`` accepted.
        height / width: the only accepted frame size, or ``0, 0`` for any size.
    """

    def __init__(self, net: nn.Module, max_window: int, height: int = 0, width: int = 0) -> None:
        super().__init__()
        if max_window < 1:
            raise ValueError(f"DeployedSegTrack: max_window must be >= 1, got {max_window}")
        if (height > 0) != (width > 0) or height < 0 or width < 0:
            raise ValueError(f"DeployedSegTrack: height and width must both be > 0 or both 0, got {height}x{width}")
        self.net = net.eval()
        self.max_window = int(max_window)
        self.height = int(height)
        self.width = int(width)
        self.num_state = int(net.state_per_level) * len(net.level_names)
        self.embedding_dim = int(net.embedding_dim)
        # plain attributes: TorchScript cannot read module-level globals
        self.range_tolerance = RANGE_TOLERANCE
        self.float_keys: List[str] = ["boxes", "scores", "masks", "embeddings"]
        # Carries the network's device and dtype through .to()/.half() (no parameter lookup in script).
        self.register_buffer("reference", torch.zeros(0, dtype=_network_dtype(net)), persistent=False)

    def forward(self, frames: Tensor, state: List[Tensor], keep: int) -> Tuple[List[Dict[str, Tensor]], List[Tensor]]:
        images = self.prepare(frames)
        self._check_stream(images, state, keep)
        detections, new_state = self.net.stream(images, state, keep)
        out: List[Dict[str, Tensor]] = []
        for det in detections:
            res: Dict[str, Tensor] = {}
            for key, value in det.items():
                res[key] = value.float() if key in self.float_keys else value
            out.append(res)
        return out, new_state

    @torch.jit.export
    def stream(self, frames: Tensor, state: List[Tensor], keep: int) -> Tuple[List[Dict[str, Tensor]], List[Tensor]]:
        """Same as ``forward`` (the name :class:`SegTrackNet` and the inference runner use)."""
        return self.forward(frames, state, keep)

    @torch.jit.export
    def prepare(self, frames: Tensor) -> Tensor:
        """Check a window and return it as the network's dtype/device, values in [0, 1]."""
        if frames.dim() != 4:
            raise RuntimeError(
                "segtrack exported model: frames must be one window [T, 3, H, W]; got a "
                + str(frames.dim())
                + "-d tensor of shape "
                + str(frames.shape)
                + " (add a leading time axis for a single frame)"
            )
        t, c, h, w = frames.shape[0], frames.shape[1], frames.shape[2], frames.shape[3]
        if c != 3:
            raise RuntimeError(
                "segtrack exported model: frames must have 3 (RGB) channels on axis 1 ([T, 3, H, W]); got shape "
                + str(frames.shape)
            )
        if t < 1 or t > self.max_window:
            raise RuntimeError(
                "segtrack exported model: a window holds 1.."
                + str(self.max_window)
                + " frames (the export's --window); got T = "
                + str(t)
            )
        if h < 1 or w < 1:
            raise RuntimeError("segtrack exported model: empty frames, shape " + str(frames.shape))
        if self.height > 0 and (h != self.height or w != self.width):
            raise RuntimeError(
                "segtrack exported model: this export takes "
                + str(self.height)
                + "x"
                + str(self.width)
                + " (HxW) frames; got "
                + str(h)
                + "x"
                + str(w)
                + " (resize the frames first)"
            )
        device = self.reference.device
        dtype = self.reference.dtype
        if frames.dtype == torch.uint8:
            # Same arithmetic as the inference runner's uint8 -> float conversion (bitwise equal).
            return frames.to(device).float().div(255.0).to(dtype)
        if not frames.is_floating_point():
            raise RuntimeError(
                "segtrack exported model: frames must be uint8 (0..255) or floating point (0..1); got "
                + dtype_name(frames.dtype)
            )
        low = float(frames.min())
        high = float(frames.max())
        if low < -self.range_tolerance or high > 1.0 + self.range_tolerance:
            raise RuntimeError(
                "segtrack exported model: float frames must lie in [0, 1]; got values in ["
                + str(low)
                + ", "
                + str(high)
                + "] (pass uint8 frames, or divide by 255)"
            )
        return frames.to(device=device, dtype=dtype)

    def _check_stream(self, images: Tensor, state: List[Tensor], keep: int) -> None:
        t = images.shape[0]
        if keep < 0 or keep > t:
            raise RuntimeError(
                "segtrack exported model: keep must lie in 0..T = 0.."
                + str(t)
                + " (frames before the next window starts); got "
                + str(keep)
            )
        if len(state) != 0 and len(state) != self.num_state:
            raise RuntimeError(
                "segtrack exported model: state must be [] (first window) or the "
                + str(self.num_state)
                + " tensors the previous call returned; got "
                + str(len(state))
                + " tensors"
            )
        for i, s in enumerate(state):
            if s.dim() != 4 or s.device != images.device or s.dtype != images.dtype:
                raise RuntimeError(
                    "segtrack exported model: state["
                    + str(i)
                    + "] is not a state this model returned (expected a 4-d "
                    + dtype_name(images.dtype)
                    + " tensor on "
                    + str(images.device)
                    + "; got shape "
                    + str(s.shape)
                    + ", "
                    + dtype_name(s.dtype)
                    + " on "
                    + str(s.device)
                    + ")"
                )


def dtype_name(dtype: torch.dtype) -> str:
    """``"float32"`` etc. (scripted code prints a dtype as its enum number, so name it here)."""
    names: Dict[str, torch.dtype] = {
        "uint8": torch.uint8,
        "int8": torch.int8,
        "int16": torch.int16,
        "int32": torch.int32,
        "int64": torch.int64,
        "bool": torch.bool,
        "float16": torch.float16,
        "bfloat16": torch.bfloat16,
        "float32": torch.float32,
        "float64": torch.float64,
    }
    for name, value in names.items():
        if dtype == value:
            return name
    return "dtype " + str(dtype)


def _network_dtype(net: nn.Module) -> torch.dtype:
    for p in net.parameters():
        return p.dtype
    return torch.float32
