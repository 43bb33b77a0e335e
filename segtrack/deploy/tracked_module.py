"""The module ``segtrack export --with-tracker`` scripts: network + detections + tracker in one file.

Contract of the scripted module (``torch.jit.load("tracked.pt")``, from Python or libtorch)::

    forward(frames: Tensor) -> List[Dict[str, Tensor]]     # push frames, get the frames finished
    finish() -> List[Dict[str, Tensor]]                    # end of the sequence: the rest
    reset() -> None                                        # start a new sequence

- ``frames``: ``uint8 [n, 3, H, W]`` RGB at the *source* resolution, ``n >= 1``, the next ``n``
  frames of the sequence (any ``n``: one frame at a time, or a whole window). All frames of a
  sequence have one size. The module resizes them to the network's input size, groups them into
  the checkpoint's windows (``window`` frames, a new window every ``keep`` frames, the emitted
  band ``offset`` frames into it: :mod:`segtrack.pipeline.windows`) and runs the network on
  each window once its last frame has arrived, carrying the recurrent state, so a caller never
  reproduces the schedule. The frames of a pushed window that are not yet emitted stay inside (at
  most ``window - 1`` frames, at the input size).
- Each returned dict is one emitted frame, in stream order: ``position`` ``int64 []`` (0-based
  count of frames pushed since ``reset``), ``track_ids`` ``int64 [M]``, ``classes`` ``int64 [M]``
  (1 car, 2 pedestrian), ``scores`` ``float32 [M]``, ``boxes`` ``float32 [M, 4]`` (x1, y1, x2,
  y2 at the source resolution), ``masks`` ``bool [M, H, W]`` (full frame, disjoint). KITTI MOTS
  wants column-major RLE: ``masks.transpose(1, 2).contiguous()`` gives each mask's pixels in that
  order, which is what both runners encode.
- ``finish()`` runs the last, shorter window (as the Python runner does at the end of a stream)
  and returns its frames; afterwards ``forward`` refuses frames until ``reset()``.

Exactness. From the network's input on, every step is the Python runner's arithmetic
(``segtrack track``): uint8 frames in the same memory layout (so the same convolution kernels),
:func:`segtrack.pipeline.streaming.frame_detections` (boxes scaled by the same float32 factors,
mask probabilities resized bilinearly in chunks of 16, thresholded) and the tracker's decisions.
The one step that is not bitwise is the resize *to* the input size when the source differs from
it: the runner uses OpenCV's ``INTER_AREA``, this module the same weights (area average on a
downscale, OpenCV's two-neighbour rule where an axis grows) computed in float64 with torch, which
differs from OpenCV's float32 / fixed-point arithmetic by at most one grey level (on the real
video: at under 0.1 % of the pixels on a downscale, ~6 % on an upscale, none at an integer
factor), so detections may differ slightly. Sources at the input size (a car's camera, exported
with ``--height/--width`` equal to its resolution) match byte for byte.

Speed: run it with TorchScript's graph optimisation off (``torch.jit.optimized_execution(False)``,
libtorch ``torch::jit::setGraphExecutorOptimize(false)``), as both runners do. Detection and
track counts change every frame, and the profiling executor re-specialises for each new shape:
about 6x slower on the test clip, with the same results.

Bad input raises ``RuntimeError`` (``torch.jit.Error`` once scripted) starting with
``segtrack tracked model:``.
"""

from typing import Dict, List, Tuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

#: Mask probabilities are resized to the source size this many detections at a time (as the
#: Python runner's ``MASK_CHUNK``: memory stays near 30 MB at 1242x375).
MASK_CHUNK = 16


class TrackedSegTrack(nn.Module):
    """Network (a :class:`segtrack.deploy.DeployedSegTrack`) + detection conversion + tracker.

    Args:
        deployed: the network wrapper (``max_window >= window``; its own fixed size, if any,
            must equal the input size below).
        tracker: a scriptable tracker with ``reset()`` and ``forward(boxes, labels, scores, masks,
            embeddings) -> Dict[str, Tensor]`` (``segtrack.deploy.scripted_tracker.ScriptedTracker``).
        window / keep / offset: the streaming schedule (:func:`segtrack.pipeline.default_keep`).
        min_size / max_size: the model config's resize rule (0 = none: the network runs at the
            source size), used when ``height``/``width`` are 0.
        height / width: a fixed network input size (the export's ``--height/--width``), or 0.
        mask_threshold: mask probability above which a pixel is foreground.
        embedding_dim: ``D`` of the embeddings (for frames without detections).
    """

    # Sequence state, typed for TorchScript (reset() clears it).
    buffer: List[Tensor]  # frames at the input size, HWC, not yet run out of the schedule
    net_state: List[Tensor]
    source_size: List[int]
    input_size: List[int]

    def __init__(
        self,
        deployed: nn.Module,
        tracker: nn.Module,
        *,
        window: int,
        keep: int,
        offset: int,
        min_size: int = 0,
        max_size: int = 0,
        height: int = 0,
        width: int = 0,
        mask_threshold: float = 0.5,
        embedding_dim: int = 128,
    ) -> None:
        super().__init__()
        if not (1 <= keep <= window and 0 <= offset <= window - keep):
            raise ValueError(f"TrackedSegTrack: need 1 <= keep <= window and 0 <= offset <= window - keep, "
                             f"got window {window}, keep {keep}, offset {offset}")
        if int(deployed.max_window) < window:
            raise ValueError(f"TrackedSegTrack: the network accepts windows of {deployed.max_window} frames, "
                             f"the schedule needs {window}")
        if (height > 0) != (width > 0) or (min_size > 0) != (max_size > 0):
            raise ValueError("TrackedSegTrack: height/width and min_size/max_size each come both > 0 or both 0")
        self.net = deployed
        self.tracker = tracker
        self.window = int(window)
        self.keep = int(keep)
        self.offset = int(offset)
        self.min_size = int(min_size)
        self.max_size = int(max_size)
        self.height = int(height)
        self.width = int(width)
        self.mask_threshold = float(mask_threshold)
        self.embedding_dim = int(embedding_dim)
        self.mask_chunk = MASK_CHUNK
        self.buffer = []
        self.net_state = []
        self.start = 0  # stream position of buffer[0]
        self.emitted_to = 0  # every position below this has been emitted
        self.pushed = 0
        self.finished = False
        self.source_size = []
        self.input_size = []

    @torch.jit.export
    def reset(self) -> None:
        """Forget the sequence: buffered frames, recurrent state, tracks (ids restart at 1)."""
        self.buffer = torch.jit.annotate(List[Tensor], [])
        self.net_state = torch.jit.annotate(List[Tensor], [])
        self.start = 0
        self.emitted_to = 0
        self.pushed = 0
        self.finished = False
        self.source_size = torch.jit.annotate(List[int], [])
        self.input_size = torch.jit.annotate(List[int], [])
        self.tracker.reset()

    def forward(self, frames: Tensor) -> List[Dict[str, Tensor]]:
        self._check_frames(frames)
        if len(self.source_size) == 0:
            h, w = frames.shape[2], frames.shape[3]
            self.source_size = [h, w]
            ih, iw = self.network_size(h, w)
            self.input_size = [ih, iw]
        out: List[Dict[str, Tensor]] = []
        small = self.resize(frames)
        for i in range(small.shape[0]):
            # a new list, never append: TorchScript may share one empty list between attributes
            self.buffer = self.buffer + [small[i]]
            self.pushed += 1
            if len(self.buffer) == self.window:
                emit_stop = self.start + self.keep + self.offset
                out.extend(self._run_window(self.keep, emit_stop))
                self.emitted_to = emit_stop
                self.buffer = self.buffer[self.keep:]
                self.start += self.keep
        return out

    @torch.jit.export
    def finish(self) -> List[Dict[str, Tensor]]:
        """Run the frames still buffered as the last window; the sequence then takes no frames."""
        out: List[Dict[str, Tensor]] = []
        stop = self.start + len(self.buffer)
        if len(self.buffer) > 0 and self.emitted_to < stop:
            out = self._run_window(min(self.keep, len(self.buffer)), stop)
            self.emitted_to = stop
        self.buffer = torch.jit.annotate(List[Tensor], [])
        self.finished = True
        return out

    @torch.jit.export
    def network_size(self, height: int, width: int) -> Tuple[int, int]:
        """``(h, w)`` the network sees for a ``height x width`` source (``inference_size``'s rule)."""
        if self.height > 0:
            return self.height, self.width
        if self.min_size <= 0:
            return height, width
        scale = min(float(self.min_size) / float(min(height, width)), float(self.max_size) / float(max(height, width)))
        return max(1, _round_half_even(height * scale)), max(1, _round_half_even(width * scale))

    @torch.jit.export
    def resize(self, frames: Tensor) -> Tensor:
        """``uint8 [n, 3, H, W]`` -> ``uint8 [n, h, w, 3]`` at the input size (contiguous HWC)."""
        hwc = frames.permute(0, 2, 3, 1)
        ih, iw = self.input_size[0], self.input_size[1]
        h, w = frames.shape[2], frames.shape[3]
        if ih == h and iw == w:
            # a copy, never a view: the frames stay buffered for later windows, and a caller may
            # reuse its frame memory (libtorch's from_blob) once forward returns
            return hwc.clone(memory_format=torch.contiguous_format)
        x = hwc.to(torch.float64)
        # OpenCV's INTER_AREA averages areas only when neither axis grows, else it is bilinear.
        linear = ih > h or iw > w
        wy = _resize_weights(h, ih, linear, x.device)
        wx = _resize_weights(w, iw, linear, x.device)
        # rows: [ih, H] @ [n, H, W*3]; columns: [iw, W] @ [n, ih, W, 3] per row
        rows = torch.matmul(wy, x.reshape(x.shape[0], h, w * 3)).reshape(x.shape[0], ih, w, 3)
        both = torch.matmul(wx, rows)
        return both.round().clamp(0, 255).to(torch.uint8).contiguous()

    def _run_window(self, keep: int, emit_stop: int) -> List[Dict[str, Tensor]]:
        # Same layout as the Python runner's frames (NHWC memory, permuted), so the same kernels.
        images = torch.stack(self.buffer).permute(0, 3, 1, 2)
        detections, state = self.net(images, self.net_state, keep)
        self.net_state = state
        out: List[Dict[str, Tensor]] = []
        for position in range(self.emitted_to, emit_stop):
            det = detections[position - self.start]
            boxes, labels, scores, masks, embeddings = self.frame_detections(det)
            result = self.tracker(boxes, labels, scores, masks, embeddings)
            result["position"] = torch.tensor(position, dtype=torch.int64)
            out.append(result)
        return out

    @torch.jit.export
    def frame_detections(self, det: Dict[str, Tensor]) -> Tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
        """One frame of network output -> ``(boxes, labels, scores, masks bool, embeddings)`` at the
        source size (``segtrack.pipeline.streaming.frame_detections``, tensor for tensor)."""
        h, w = self.source_size[0], self.source_size[1]
        ih, iw = self.input_size[0], self.input_size[1]
        boxes = det["boxes"].float()
        device = boxes.device
        n = boxes.shape[0]
        if n == 0:
            emb = det["embeddings"]
            dim = emb.shape[-1] if emb.dim() == 2 and emb.shape[-1] > 0 else self.embedding_dim
            return (torch.zeros((0, 4), dtype=torch.float32, device=device),
                    torch.zeros((0,), dtype=torch.int64, device=device),
                    torch.zeros((0,), dtype=torch.float32, device=device),
                    torch.zeros((0, h, w), dtype=torch.bool, device=device),
                    torch.zeros((0, dim), dtype=torch.float32, device=device))
        if ih != h or iw != w:
            scale = torch.tensor([w / iw, h / ih, w / iw, h / ih], dtype=boxes.dtype, device=device)
            boxes = boxes * scale
        probs = det["masks"]
        if probs.dim() == 3:
            probs = probs.unsqueeze(1)
        chunks: List[Tensor] = []
        for i in range(0, n, self.mask_chunk):
            chunk = probs[i:i + self.mask_chunk].float()
            if chunk.shape[-2] != h or chunk.shape[-1] != w:
                chunk = F.interpolate(chunk, size=[h, w], mode="bilinear", align_corners=False)
            chunks.append(chunk[:, 0] > self.mask_threshold)
        return boxes, det["labels"], det["scores"].float(), torch.cat(chunks), det["embeddings"].float()

    def _check_frames(self, frames: Tensor) -> None:
        if self.finished:
            raise RuntimeError("segtrack tracked model: finish() ended this sequence; call reset() before new frames")
        if frames.dim() != 4 or frames.shape[1] != 3 or frames.shape[0] < 1:
            raise RuntimeError("segtrack tracked model: frames must be uint8 [n, 3, H, W] RGB with n >= 1; got shape "
                               + str(frames.shape))
        if frames.dtype != torch.uint8:
            raise RuntimeError("segtrack tracked model: frames must be uint8 (0..255 RGB); got another dtype")
        h, w = frames.shape[2], frames.shape[3]
        if h < 1 or w < 1:
            raise RuntimeError("segtrack tracked model: empty frames, shape " + str(frames.shape))
        if len(self.source_size) == 2 and (h != self.source_size[0] or w != self.source_size[1]):
            raise RuntimeError("segtrack tracked model: every frame of a sequence has one size; the sequence is "
                               + str(self.source_size[0]) + "x" + str(self.source_size[1]) + " (HxW), got "
                               + str(h) + "x" + str(w) + " (call reset() for a new sequence)")


def _round_half_even(x: float) -> int:
    """Python's ``round`` (ties to even), which ``inference_size`` uses."""
    low = int(torch.floor(torch.tensor(x, dtype=torch.float64)).item())
    frac = x - float(low)
    if frac > 0.5:
        return low + 1
    if frac < 0.5:
        return low
    return low + (low % 2)


def _resize_weights(source: int, target: int, linear: bool, device: torch.device) -> Tensor:
    """``float64 [target, source]``: each output pixel's weights over the source pixels, by
    OpenCV's ``INTER_AREA`` rules.

    Area (``linear`` false, neither axis grows): the share of each source pixel inside the output
    pixel's footprint. Otherwise (an axis grows) OpenCV interpolates two neighbours on each axis:
    output ``i`` starts at source ``s = floor(i * source / target)`` and takes the fraction ``f``
    of the next pixel that the output pixel's footprint reaches into, ``f = frac((i + 1) -
    (s + 1) * target / source)`` (0 where that is <= 0 or at the last source pixel).
    """
    j = torch.arange(source, dtype=torch.float64, device=device)
    i = torch.arange(target, dtype=torch.float64, device=device).unsqueeze(1)
    if not linear:
        step = float(source) / float(target)
        low = i * step
        high = (i + 1.0) * step
        overlap = torch.minimum(j + 1.0, high) - torch.maximum(j, low)
        return overlap.clamp(min=0.0) / step
    start = torch.floor(i * (float(source) / float(target)))
    frac = (i + 1.0) - (start + 1.0) * (float(target) / float(source))
    frac = torch.where(frac <= 0.0, torch.zeros_like(frac), frac - torch.floor(frac))
    last = start >= float(source - 1)
    frac = torch.where(last, torch.zeros_like(frac), frac)
    start = torch.where(last, torch.full_like(start, float(source - 1)), start)
    return (j == start).to(torch.float64) * (1.0 - frac) + (j == start + 1.0).to(torch.float64) * frac
