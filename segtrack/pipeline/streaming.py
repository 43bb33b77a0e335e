"""Network + sequence -> per-frame detections at the source resolution, streamed.

:func:`stream_detections` is the one loop that turns a network and the frames of a sequence into
the tracker's input: ``segtrack track`` / ``infer.py``, ``segtrack tune`` and validation during
training all run it, so what validation scores is what users run. For each sequence it

1. resizes each frame once to the network's input size (:func:`inference_size`);
2. groups the frames into overlapping windows (:mod:`segtrack.pipeline.windows`) and runs
   ``SegTrackNet.stream(images, state, keep)`` on each, carrying the recurrent state;
3. maps each emitted frame's detections back to the source resolution (:func:`frame_detections`:
   boxes scaled, mask probabilities resized bilinearly, then thresholded).

Score floor. A caller whose tracker can never accept a detection below some score (the lowest
``score_threshold`` / ``low_score_threshold`` of its tracker configs,
:func:`segtrack.pipeline.score_floor`) passes it as ``min_score``: those detections are left out
inside the network (``TrackRoIHeads.min_output_score``: no mask head, association vector or
paste into the frame for them) and before the resize to the source size, so the tracker gets
exactly the detections it can use and the tracks do not change.

At most one window of frames is held, so memory stays flat however long the sequence is.

Input size. The network runs at the size its :class:`~segtrack.models.ModelConfig` asks for: with
``min_size``/``max_size`` set, a frame is scaled so that its shorter side is ``min_size`` unless
that makes its longer side exceed ``max_size`` (then the longer side is ``max_size``), aspect ratio
kept (torchvision's rule); with both ``None``, frames are fed at the source resolution.
``input_size=(h, w)`` overrides both.

Windows (:class:`StreamSettings`). ``window`` is the number of frames per network call: by default
the window the checkpoint was trained with (recorded by training), else 8 (Track R-CNN's).
``keep`` (frames emitted per window) and the emitted band's offset follow the temporal module
(:func:`default_keep`): ``bilstm`` ``keep = T // 2``, offset 0 (each frame sees at least ``T / 2``
future frames); ``conv3d`` with ``L`` layers ``keep = max(1, T - 2L)`` centred (every emitted frame
sees its full ``±L`` receptive field); ``lstm`` and ``none`` ``keep = T`` (no overlap: the state
carries the past). A config's ``stream_overlap`` replaces that rule (the Table-3 Bi-ConvLSTM
configs stream with 0: every frame through the network once). An explicit ``keep`` starts the
band at offset 0.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import time
from contextlib import contextmanager, nullcontext
from dataclasses import asdict, dataclass
from typing import Any, Iterable, Iterator, Mapping, Protocol, TypeVar

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from segtrack.pipeline.windows import check_window, iter_windows
from segtrack.tracking import FrameDetections

if TYPE_CHECKING:  # the exported-model runner streams without importing the network code
    from segtrack.models.config import ModelConfig

#: Window length when neither the caller nor the checkpoint gives one (Track R-CNN's).
DEFAULT_WINDOW = 8
#: Mask probability above which a pixel is foreground, when neither caller nor checkpoint gives one.
DEFAULT_MASK_THRESHOLD = 0.5
#: Key of the streaming settings (:meth:`StreamSettings.to_dict`) in a checkpoint's hyper_parameters.
STREAMING_KEY = "streaming"
# Masks are resized to the source resolution in chunks: 100 detections at 1242x375 in float32
# would be ~190 MB at once; 16 keep it near 30 MB.
MASK_CHUNK = 16
#: The per-detection tensors of a frame's network output (first dimension N).
DETECTION_KEYS = ("boxes", "labels", "scores", "masks", "embeddings")


class HasImage(Protocol):
    """A frame of a sequence: ``image`` is ``uint8 [H, W, 3]`` RGB (e.g. ``segtrack.inference.Frame``)."""

    image: np.ndarray


FrameT = TypeVar("FrameT", bound=HasImage)


def inference_size(model_config: ModelConfig, height: int, width: int) -> tuple[int, int]:
    """``(h, w)`` the network sees for a ``height x width`` source (see the module docstring)."""
    min_size, max_size = model_config.min_size, model_config.max_size
    if min_size is None or max_size is None:
        return (height, width)
    scale = min(float(min_size) / min(height, width), float(max_size) / max(height, width))
    return (max(1, int(round(height * scale))), max(1, int(round(width * scale))))


def default_keep(model_config: ModelConfig, window: int) -> tuple[int, int]:
    """``(keep, offset)`` for the model's temporal module (see the module docstring).

    A config's ``stream_overlap`` (frames consecutive windows share), where set, replaces the
    module's rule: ``keep = max(1, window - overlap)``, the band centred for ``conv3d`` (its
    context lies on both sides), else at offset 0.
    """
    overlap = getattr(model_config, "stream_overlap", None)
    if overlap is not None:
        keep = max(1, window - int(overlap))
        return (keep, (window - keep) // 2 if model_config.temporal == "conv3d" else 0)
    if model_config.temporal == "bilstm":
        return (max(1, window // 2), 0)
    if model_config.temporal == "conv3d":
        keep = max(1, window - 2 * int(model_config.temporal_layers))
        return (keep, (window - keep) // 2)
    return (window, 0)


@dataclass(frozen=True)
class StreamSettings:
    """How a network streams over a sequence: windows of ``window`` frames, ``keep`` emitted per
    window starting ``offset`` into it, mask probabilities above ``mask_threshold`` foreground.

    Training records the settings its validation ran with in the checkpoint
    (``hyper_parameters["streaming"]``, :meth:`to_dict`); :meth:`resolve` reads them back.
    """

    window: int
    keep: int
    offset: int
    mask_threshold: float = DEFAULT_MASK_THRESHOLD

    def __post_init__(self) -> None:
        check_window(self.window, self.keep, self.offset)
        if not 0.0 <= self.mask_threshold < 1.0:
            raise ValueError(f"mask_threshold must be in [0, 1), got {self.mask_threshold!r}")

    @classmethod
    def resolve(
        cls,
        model_config: ModelConfig,
        recorded: Mapping[str, Any] | None = None,
        window: int | None = None,
        keep: int | None = None,
        mask_threshold: float | None = None,
    ) -> "StreamSettings":
        """The settings to run: each argument given wins, then the checkpoint's ``recorded``
        settings (the training window and mask threshold), then the defaults (8 frames, 0.5).

        ``keep``/``offset`` always follow the temporal module's rule (:func:`default_keep`) for
        the resolved window unless ``keep`` is given (then offset 0): a recorded window with an
        explicit ``--window`` must not inherit a ``keep`` computed for another length.
        """
        recorded = dict(recorded or {})
        if window is None:
            window = int(recorded.get("window", DEFAULT_WINDOW))
        if keep is None:
            keep_, offset = default_keep(model_config, window)
        else:
            keep_, offset = keep, 0
        if mask_threshold is None:
            mask_threshold = float(recorded.get("mask_threshold", DEFAULT_MASK_THRESHOLD))
        return cls(window, keep_, offset, mask_threshold)

    def to_dict(self) -> dict[str, Any]:
        """Plain types, with the rule that gave ``keep``/``offset`` (for a reader of the checkpoint)."""
        return {**asdict(self), "keep_rule": "temporal"}


def stream_detections(
    net: torch.nn.Module,
    cfg: ModelConfig,
    frames: Iterable[FrameT],
    window: int,
    keep: int,
    offset: int,
    device: str | torch.device = "cpu",
    half: bool = False,
    input_size: tuple[int, int] | None = None,
    mask_threshold: float = DEFAULT_MASK_THRESHOLD,
    info: dict[str, Any] | None = None,
    min_score: float = 0.0,
) -> Iterator[tuple[FrameT, FrameDetections]]:
    """``(frame, detections at the frame's resolution)`` for every frame of ``frames``, in order.

    Steps 1-3 of the module docstring: frames are resized once, grouped into windows of
    ``window`` frames emitting ``keep`` (starting ``offset`` into the window), and the recurrent
    state is carried from window to window. ``net`` is anything with ``SegTrackNet.stream``'s
    contract, already on ``device`` and in eval mode. ``half`` runs it under float16 autocast
    (CUDA); an autocast the caller entered (Lightning's mixed precision) stays in force. ``info``
    (if given) receives ``size`` (the source ``(h, w)``), ``input`` (the network's) and
    ``net_seconds``. Detections scoring below ``min_score`` are left out (the module docstring's
    "Score floor"; 0.0, the default, keeps every detection).
    """
    check_window(window, keep, offset)
    min_score = check_min_score(min_score)
    info = {} if info is None else info
    info.setdefault("net_seconds", 0.0)
    emb_dim = int(cfg.embedding_dim)

    def prepared() -> Iterator[tuple[FrameT, np.ndarray]]:
        # Each frame is resized once, however many windows it is part of.
        for frame in frames:
            h, w = frame.image.shape[:2]
            if "size" not in info:
                info["size"] = (h, w)
                info["input"] = input_size if input_size is not None else inference_size(cfg, h, w)
            ih, iw = info["input"]
            small = frame.image if (ih, iw) == (h, w) else cv2.resize(frame.image, (iw, ih), interpolation=cv2.INTER_AREA)
            yield frame, small

    autocast = torch.autocast("cuda", dtype=torch.float16) if half else nullcontext()
    cuda = torch.device(device).type == "cuda"
    state: list[torch.Tensor] = []
    with network_score_floor(net, min_score):
        for win in iter_windows(prepared(), window, keep, offset):
            images = torch.from_numpy(np.stack([small for _, small in win.items]))
            images = images.to(device).permute(0, 3, 1, 2).float().div_(255.0)
            t0 = time.perf_counter()
            with torch.inference_mode(), autocast:
                detections, state = net.stream(images, state, win.plan.keep)
            if cuda:
                torch.cuda.synchronize()
            info["net_seconds"] += time.perf_counter() - t0
            if len(detections) != win.plan.length:
                raise RuntimeError(f"network returned {len(detections)} detection dicts for a window of {win.plan.length} frames")
            first = win.plan.emit_start - win.plan.start
            for j, (frame, _small) in enumerate(win.emitted):
                size = (int(frame.image.shape[0]), int(frame.image.shape[1]))
                yield frame, frame_detections(detections[first + j], size, info["input"], mask_threshold, emb_dim, min_score)
            del detections, images


def check_min_score(min_score: float) -> float:
    """``min_score`` as a float in ``[0, 1]`` (a score floor), else ``ValueError`` naming it."""
    value = float(min_score)
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"min_score must be a score in [0, 1], got {min_score!r}")
    return value


@contextmanager
def network_score_floor(net: torch.nn.Module, min_score: float) -> Iterator[None]:
    """Inside the block, ``net.roi_heads.min_output_score`` is ``min_score`` (restored on exit).

    Only a network with that attribute (``SegTrackNet``, eager or scripted) has one; for any other
    (an exported wrapper) nothing changes and :func:`frame_detections` alone leaves the
    detections below the floor out.
    """
    heads = getattr(net, "roi_heads", None)
    previous = getattr(heads, "min_output_score", None) if heads is not None else None
    if not isinstance(previous, float):
        yield
        return
    heads.min_output_score = float(min_score)
    try:
        yield
    finally:
        heads.min_output_score = previous


def frame_detections(
    det: Mapping[str, torch.Tensor],
    source_size: tuple[int, int],
    input_size: tuple[int, int],
    mask_threshold: float,
    emb_dim: int,
    min_score: float = 0.0,
) -> FrameDetections:
    """One frame of network output (at ``input_size``) -> ``FrameDetections`` at ``source_size``.

    ``det``: ``boxes [N, 4]``, ``labels [N]``, ``scores [N]``, ``masks [N, 1, h, w]``
    probabilities, ``embeddings [N, D]``. Detections scoring below ``min_score`` (compared in
    float32, as the tracker compares) are left out first; the rest keep their order. Boxes are
    scaled by the size ratio; masks are resized bilinearly (probabilities, so the threshold is
    applied at the source resolution, like upsampling Mask R-CNN's masks). The one place masks go
    back to the source size.
    """
    h, w = source_size
    ih, iw = input_size
    if min_score > 0.0:
        det = detections_at_least(det, min_score)
    n = int(det["boxes"].shape[0])
    if n == 0:
        emb = det["embeddings"]
        return FrameDetections.empty(h, w, int(emb.shape[-1]) if emb.ndim == 2 and emb.shape[-1] > 0 else emb_dim)
    boxes = det["boxes"].float()
    if (ih, iw) != (h, w):
        scale = torch.tensor([w / iw, h / ih, w / iw, h / ih], dtype=boxes.dtype, device=boxes.device)
        boxes = boxes * scale
    probs = det["masks"]
    if probs.ndim == 3:
        probs = probs[:, None]
    masks = np.empty((n, h, w), dtype=bool)
    for i in range(0, n, MASK_CHUNK):
        chunk = probs[i : i + MASK_CHUNK].float()
        if chunk.shape[-2:] != (h, w):
            chunk = F.interpolate(chunk, size=(h, w), mode="bilinear", align_corners=False)
        masks[i : i + MASK_CHUNK] = (chunk[:, 0] > mask_threshold).cpu().numpy()
    return FrameDetections(
        boxes=boxes.cpu().numpy(),
        labels=det["labels"].cpu().numpy(),
        scores=det["scores"].float().cpu().numpy(),
        masks=masks,
        embeddings=det["embeddings"].float().cpu().numpy(),
    )


def detections_at_least(det: Mapping[str, torch.Tensor], min_score: float) -> Mapping[str, torch.Tensor]:
    """``det`` (one frame's network output) without the detections scoring below ``min_score``."""
    keep = torch.where(det["scores"].float() >= min_score)[0]
    if int(keep.numel()) == int(det["scores"].shape[0]):
        return det
    return {key: (value[keep] if key in DETECTION_KEYS else value) for key, value in det.items()}
