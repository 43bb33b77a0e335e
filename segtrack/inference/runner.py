"""Streaming inference: network + tracker over each sequence of a source, written as it goes.

:func:`track_source` is the one entry point (``infer.py`` / ``segtrack track`` wrap it). For each
sequence of the source (see :mod:`segtrack.inference.sources`) it

1. reads frames one at a time and resizes each once to the network's input size;
2. groups them into overlapping windows (:mod:`segtrack.inference.windows`) and runs
   ``SegTrackNet.stream(images, state, keep)`` on each, carrying the recurrent state;
3. maps each emitted frame's detections back to the source resolution (boxes scaled, mask
   probabilities resized bilinearly, then thresholded), tracks them with a fresh
   :class:`segtrack.tracking.Tracker`, and writes the frame (txt line(s), optional PNG map, overlay
   video frame) before dropping it.

At most one window of frames is held, so memory stays flat however long the video is.

Input size. The network runs at the size its checkpoint's :class:`~segtrack.models.ModelConfig`
asks for: with ``min_size``/``max_size`` set, a frame is scaled so that its shorter side is
``min_size`` unless that makes its longer side exceed ``max_size`` (then the longer side is
``max_size``), aspect ratio kept (torchvision's rule); with both ``None`` (the data layer resized
the training images), frames are fed at the source resolution. ``input_size=(h, w)`` overrides
both. Outputs are always written at the source resolution.

Windows. ``window`` defaults to 8 frames (Track R-CNN's). ``keep`` (frames emitted per window)
and the emitted band's offset default by temporal module: ``bilstm`` ``keep = T // 2``, offset 0
(each frame sees at least ``T / 2`` future frames); ``conv3d`` with ``L`` layers
``keep = max(1, T - 2L)`` centred (every emitted frame sees its full ``±L`` receptive field);
``lstm`` and ``none`` ``keep = T`` (no overlap: the state carries the past).

Corrupt frames are reported on stderr and skipped (see :mod:`segtrack.inference.sources`): the
txt has no lines for them and later frames keep their true indices; the overlay video leaves them
out; ``summary.json`` lists them. The whole ``out_dir`` is built with
:func:`segtrack.utils.atomic.atomic_directory`: on any error nothing is left half-written.

``summary.json``::

    {"frames": int, "fps": float, "tracks": {"car": int, "pedestrian": int},
     "sequences": {"<seq>": {"frames": int, "frames_expected": int | null, "size": [H, W],
                             "input_size": [h, w], "fps": float, "network_fps": float,
                             "tracks": {"car": int, "pedestrian": int}, "objects": int,
                             "skipped_frames": [{"index": int, "reason": str}], "outputs": {...}}},
     "window": int, "keep": int, "offset": int, "device": str, "half": bool,
     "checkpoint": str | null, "model": {"temporal": str, "backbone_depth": int, ...},
     "tracker": {...}}

``fps`` counts everything (decoding, network, tracking, writing); ``network_fps`` is emitted
frames per second of network time (overlapping windows make it lower than the per-call rate).
"""

from __future__ import annotations

import json
import os
import time
from contextlib import ExitStack, nullcontext
from pathlib import Path
from typing import Any, Iterator, Sequence

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from segtrack.data.mots_txt import CAR, CLASS_NAMES, PEDESTRIAN
from segtrack.inference.progress import Progress
from segtrack.inference.sources import CorruptFrame, Frame, FrameSource, open_sources
from segtrack.inference.windows import check_window, iter_windows
from segtrack.inference.writers import MotsTxtWriter, OverlayRenderer, OverlayVideoWriter, PngInstanceWriter
from segtrack.tracking import FrameDetections, Tracker, TrackerConfig
from segtrack.utils.atomic import atomic_directory, atomic_write_text

DEFAULT_WINDOW = 8
# Masks are resized to the source resolution in chunks: 100 detections at 1242x375 in float32
# would be ~190 MB at once; 16 keep it near 30 MB.
MASK_CHUNK = 16


def inference_size(model_config: Any, height: int, width: int) -> tuple[int, int]:
    """``(h, w)`` the network sees for a ``height x width`` source (see the module docstring)."""
    min_size = getattr(model_config, "min_size", None)
    max_size = getattr(model_config, "max_size", None)
    if min_size is None or max_size is None:
        return (height, width)
    scale = min(float(min_size) / min(height, width), float(max_size) / max(height, width))
    return (max(1, int(round(height * scale))), max(1, int(round(width * scale))))


def default_keep(model_config: Any, window: int) -> tuple[int, int]:
    """``(keep, offset)`` for the model's temporal module (see the module docstring)."""
    temporal = getattr(model_config, "temporal", "none")
    if temporal == "bilstm":
        return (max(1, window // 2), 0)
    if temporal == "conv3d":
        layers = int(getattr(model_config, "temporal_layers", 1))
        keep = max(1, window - 2 * layers)
        return (keep, (window - keep) // 2)
    return (window, 0)


def resolve_network(network: Any, model_config: Any) -> tuple[torch.nn.Module, Any, dict[str, Any] | None]:
    """``(net, model_config, checkpoint meta or None)``."""
    if isinstance(network, (str, os.PathLike)):
        from segtrack.training.checkpoint import load_network

        net, cfg, meta = load_network(network, map_location="cpu")
        return net, cfg, meta
    if not isinstance(network, torch.nn.Module):
        raise TypeError(f"network must be a SegTrackNet or a checkpoint path, got {type(network).__name__}")
    cfg = model_config
    if cfg is None:
        cfg = getattr(network, "config", None) or getattr(network, "cfg", None)
    if cfg is None:
        raise ValueError("track_source: pass model_config= (the network's ModelConfig); the network does not carry one")
    return network, cfg, None


def resolve_tracker_config(tracker_config: Any, from_checkpoint: dict[str, Any] | None) -> TrackerConfig:
    if tracker_config is None:
        # The tracker the training run validated with travels in the checkpoint.
        return TrackerConfig.from_dict(from_checkpoint) if from_checkpoint else TrackerConfig()
    if isinstance(tracker_config, TrackerConfig):
        return tracker_config
    if isinstance(tracker_config, dict):
        return TrackerConfig.from_dict(tracker_config)
    path = Path(tracker_config)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: tracker config not found")
    return TrackerConfig.from_yaml(path)


def track_source(
    network: Any,
    source: str | os.PathLike | Sequence[FrameSource],
    out_dir: str | os.PathLike,
    tracker_config: Any = None,
    window: int | None = None,
    keep: int | None = None,
    device: str = "cpu",
    half: bool = False,
    write_png: bool = False,
    write_video: bool = True,
    trajectories: bool = False,
    overwrite: bool = False,
    seqmap: str | os.PathLike | None = None,
    progress: bool = True,
    max_frames: int | None = None,
    model_config: Any = None,
    input_size: tuple[int, int] | None = None,
    mask_threshold: float = 0.5,
) -> dict[str, Any]:
    """Run ``network`` + tracker over every sequence of ``source``; write results to ``out_dir``.

    Args:
        network: a ``SegTrackNet`` (then ``model_config`` or ``network.config`` gives its
            ``ModelConfig``) or the path of a segtrack checkpoint (loaded with
            ``segtrack.training.load_network``).
        source: a video file, image folder, KITTI sequence folder or dataset root (with
            ``seqmap``), or a list of :class:`FrameSource`.
        tracker_config: a ``TrackerConfig``, its dict, a YAML path, or ``None``: the tracker
            config stored in the checkpoint if there is one, else ``TrackerConfig()`` (Track
            R-CNN's values, as in ``configs/tracker/default.yaml``).
        window / keep: window length ``T`` and frames emitted per window (see module docstring).
        device / half: ``"cpu"`` or ``"cuda[:i]"``; ``half`` runs the network under float16
            autocast (CUDA only).
        write_png / write_video / trajectories: optional outputs.
        overwrite: replace an existing ``out_dir`` (refused otherwise: ``FileExistsError``).
        max_frames: read at most this many frames of each sequence.
        input_size: ``(h, w)`` overriding the size derived from the model config.

    Returns the summary dict also written to ``out_dir/summary.json``.
    Raises ``FileExistsError``, ``FileNotFoundError``, ``ValueError`` (bad sources, checkpoints,
    options); ``out_dir`` is then left as it was.
    """
    out_path = Path(out_dir)
    if out_path.exists() and not overwrite:
        raise FileExistsError(f"output {out_path} exists; pass --overwrite to replace it")
    if half and not str(device).startswith("cuda"):
        raise ValueError("--half needs a CUDA device (--device cuda); float16 on CPU is not supported")
    if str(device).startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"--device {device}: CUDA is not available on this machine")
    if input_size is not None and (len(input_size) != 2 or min(input_size) < 1):
        raise ValueError(f"input_size must be (height, width) with positive sides, got {input_size}")
    sources = list(source) if isinstance(source, (list, tuple)) else open_sources(source, seqmap, max_frames)
    if not sources:
        raise ValueError(f"{source}: no sequences to run")
    names = [s.name for s in sources]
    if len(set(names)) != len(names):
        raise ValueError(f"{source}: sequence names repeat ({names}); each needs its own <seq>.txt")
    net, cfg, meta = resolve_network(network, model_config)
    tracker_cfg = resolve_tracker_config(tracker_config, meta.get("tracker_config") if meta else None)
    T = DEFAULT_WINDOW if window is None else window
    if keep is None:
        keep_, offset = default_keep(cfg, T)
    else:
        keep_, offset = keep, 0
    check_window(T, keep_, offset)

    net = net.to(device).eval()
    started = time.perf_counter()
    summary: dict[str, Any] = {
        "frames": 0,
        "fps": 0.0,
        "tracks": {"car": 0, "pedestrian": 0},
        "sequences": {},
        "window": T,
        "keep": keep_,
        "offset": offset,
        "device": str(device),
        "half": bool(half),
        "checkpoint": meta["path"] if meta else None,
        "model": _model_summary(cfg),
        "tracker": tracker_cfg.to_dict(),
    }
    with atomic_directory(out_path, overwrite=overwrite) as tmp:
        for src in sources:
            seq = _run_sequence(
                net, cfg, src, tmp, tracker_cfg, T, keep_, offset, device, half, write_png, write_video,
                trajectories, progress, input_size, mask_threshold,
            )
            summary["sequences"][src.name] = seq
            summary["frames"] += seq["frames"]
            for name in ("car", "pedestrian"):
                summary["tracks"][name] += seq["tracks"][name]
        elapsed = time.perf_counter() - started
        summary["fps"] = summary["frames"] / elapsed if elapsed > 0 else 0.0
        atomic_write_text(tmp / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary


def _model_summary(cfg: Any) -> dict[str, Any]:
    keys = ("backbone_depth", "pono_stages", "temporal", "temporal_layers", "association_source", "min_size", "max_size")
    return {k: getattr(cfg, k) for k in keys if hasattr(cfg, k)}


def _run_sequence(
    net: torch.nn.Module,
    cfg: Any,
    src: FrameSource,
    out: Path,
    tracker_cfg: Any,
    window: int,
    keep: int,
    offset: int,
    device: str,
    half: bool,
    write_png: bool,
    write_video: bool,
    trajectories: bool,
    show_progress: bool,
    input_size: tuple[int, int] | None,
    mask_threshold: float,
) -> dict[str, Any]:
    bar = Progress(src.name, src.expected_frames(), enabled=show_progress)

    def on_corrupt(source: FrameSource, item: CorruptFrame) -> None:
        bar.message(f"warning: {source.path}: frame {item.index} skipped: {item.reason}")

    src.on_corrupt = on_corrupt
    tracker = Tracker(tracker_cfg)
    renderer = OverlayRenderer(trajectories=trajectories)
    track_ids: dict[int, set[int]] = {CAR: set(), PEDESTRIAN: set()}
    info: dict[str, Any] = {}
    frames_done = 0
    started = time.perf_counter()
    outputs = {"txt": f"{src.name}.txt"}
    if write_png:
        outputs["png"] = f"instances/{src.name}"
    if write_video:
        outputs["video"] = f"{src.name}_overlay.mp4"

    with ExitStack() as stack:
        txt = stack.enter_context(MotsTxtWriter(out / outputs["txt"]))
        png = PngInstanceWriter(out / outputs["png"]) if write_png else None
        video: OverlayVideoWriter | None = None
        objects_written = 0
        for frame, dets in stream_detections(
            net, cfg, src, window, keep, offset, device, half, input_size, mask_threshold, info
        ):
            h, w = frame.size
            tracked = tracker.update(dets)
            objects_written += txt.write_frame(frame.index, tracked, h, w)
            for obj in tracked:
                track_ids.setdefault(int(obj.class_id), set()).add(int(obj.track_id))
            if png is not None:
                png.write_frame(frame.index, tracked, h, w)
            if write_video:
                if video is None:
                    video = stack.enter_context(OverlayVideoWriter(out / outputs["video"], src.fps, (h, w)))
                video.write(renderer.render(frame.image, tracked))
            frames_done += 1
            bar.update()
    bar.close()
    elapsed = time.perf_counter() - started
    return {
        "frames": frames_done,
        "frames_expected": src.expected_frames(),
        "size": list(info["size"]) if "size" in info else None,
        "input_size": list(info["input"]) if "input" in info else None,
        "fps": frames_done / elapsed if elapsed > 0 else 0.0,
        "network_fps": frames_done / info["net_seconds"] if info.get("net_seconds") else 0.0,
        "tracks": {CLASS_NAMES[c]: len(track_ids.get(c, ())) for c in (CAR, PEDESTRIAN)},
        "objects": objects_written,
        "skipped_frames": [{"index": c.index, "reason": c.reason} for c in src.corrupt],
        "outputs": outputs,
    }


def stream_detections(
    net: torch.nn.Module,
    cfg: Any,
    src: FrameSource,
    window: int,
    keep: int,
    offset: int,
    device: str = "cpu",
    half: bool = False,
    input_size: tuple[int, int] | None = None,
    mask_threshold: float = 0.5,
    info: dict[str, Any] | None = None,
) -> Iterator[tuple[Frame, FrameDetections]]:
    """``(frame, detections at the frame's resolution)`` for every frame of ``src``, in order.

    Steps 1-3 of the module docstring without the tracker: frames are resized once, grouped into
    windows of ``window`` frames emitting ``keep`` (starting ``offset`` into the window), and the
    recurrent state is carried from window to window. ``info`` (if given) receives ``size`` (the
    source ``(h, w)``), ``input`` (the network's) and ``net_seconds``.
    """
    info = {} if info is None else info
    info.setdefault("net_seconds", 0.0)
    emb_dim = int(getattr(cfg, "embedding_dim", 128))

    def prepared() -> Iterator[tuple[Frame, np.ndarray]]:
        # Each frame is resized once, however many windows it is part of.
        for frame in src:
            h, w = frame.size
            if "size" not in info:
                info["size"] = (h, w)
                info["input"] = input_size if input_size is not None else inference_size(cfg, h, w)
            ih, iw = info["input"]
            small = frame.image if (ih, iw) == (h, w) else cv2.resize(frame.image, (iw, ih), interpolation=cv2.INTER_AREA)
            yield frame, small

    autocast = torch.autocast("cuda", dtype=torch.float16) if half else nullcontext()
    state: list[torch.Tensor] = []
    for win in iter_windows(prepared(), window, keep, offset):
        images = torch.from_numpy(np.stack([small for _, small in win.items]))
        images = images.to(device).permute(0, 3, 1, 2).float().div_(255.0)
        t0 = time.perf_counter()
        with torch.inference_mode(), autocast:
            detections, state = net.stream(images, state, win.plan.keep)
        if str(device).startswith("cuda"):
            torch.cuda.synchronize()
        info["net_seconds"] += time.perf_counter() - t0
        if len(detections) != win.plan.length:
            raise RuntimeError(f"network returned {len(detections)} detection dicts for a window of {win.plan.length} frames")
        first = win.plan.emit_start - win.plan.start
        for j, (frame, _small) in enumerate(win.emitted):
            yield frame, _frame_detections(detections[first + j], frame.size, info["input"], mask_threshold, emb_dim)
        del detections, images


def _frame_detections(
    det: dict[str, torch.Tensor],
    source_size: tuple[int, int],
    input_size: tuple[int, int],
    mask_threshold: float,
    emb_dim: int,
) -> FrameDetections:
    """One frame of network output (at ``input_size``) -> ``FrameDetections`` at ``source_size``.

    ``det``: ``boxes [N, 4]``, ``labels [N]``, ``scores [N]``, ``masks [N, 1, h, w]``
    probabilities, ``embeddings [N, D]``. Boxes are scaled by the size ratio; masks are resized
    bilinearly (probabilities, so the threshold is applied at the source resolution).
    """
    h, w = source_size
    ih, iw = input_size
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
