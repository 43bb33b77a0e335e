"""Export a trained network as one TorchScript file with its metadata (``segtrack export``).

    >>> from segtrack.deploy import ExportOptions, export_checkpoint
    >>> report = export_checkpoint("last.ckpt", "model.pt", ExportOptions(window=8, height=375, width=1242))

The file holds ``torch.jit.script(DeployedSegTrack(net))`` (see
:mod:`segtrack.deploy.deployed_module` for the signature) and ``meta.json`` (see
:mod:`segtrack.deploy.metadata`). It is written atomically: a failed export leaves nothing.
With ``ExportOptions(with_tracker=True)`` (``segtrack export --with-tracker``) it holds instead
``torch.jit.script(TrackedSegTrack(...))``: network, detection conversion and
:class:`~segtrack.deploy.scripted_tracker.ScriptedTracker` built from the tracker config, fed
source-resolution frames and returning tracks (:mod:`segtrack.deploy.tracked_module`).

Before the file is written, the saved bytes are loaded back and one short window (seeded random
frames at the export size) is run through both the loaded module and the eager network; a
mismatch raises :class:`ExportError` (``ExportOptions(verify=False)`` skips this). A tracked file
is checked the same way over a short sequence: loaded file and eager module must give the same
tracks (ids, classes, masks equal; boxes and scores within the tolerance).

Both kinds record in ``meta.json`` under ``"torchscript"`` what ``torch.jit.script`` printed
(on torch 2.14 a ``FutureWarning`` that TorchScript is deprecated) and what that means for how
long the file loads.
"""

from __future__ import annotations

import copy
import io
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torchvision

from segtrack import __version__
from segtrack.data.mots_objects import CLASS_NAMES
from segtrack.deploy.compare import DetectionMismatch, compare_detections
from segtrack.deploy.deployed_module import DeployedSegTrack
from segtrack.deploy.load import quiet_jit_deprecation
from segtrack.deploy.metadata import (
    FORMAT,
    FORMAT_VERSION,
    META_FILE,
    NETWORK,
    NETWORK_AND_TRACKER,
    SIGNATURE,
    TRACKED_FORMAT_VERSION,
    TRACKED_OUTPUTS,
    TRACKED_SIGNATURE,
    metadata_json,
    training_record,
)
from segtrack.deploy.scripted_tracker import ScriptedTracker
from segtrack.deploy.tracked_module import TrackedSegTrack
from segtrack.models.checkpoint import load_network
from segtrack.models.config import ModelConfig
from segtrack.models.transform import IMAGENET_MEAN, IMAGENET_STD
from segtrack.pipeline import DEFAULT_WINDOW, TrackerConfigLike, check_device, default_keep, inference_size, resolve_tracker_config
from segtrack.utils.atomic import atomic_write_bytes

# The verification window: few small frames keep the check to seconds even for cfg9 on a CPU.
VERIFY_FRAMES = 2
VERIFY_SIZE = (96, 320)  # used (through the config's resize rule) when the export fixes no size
VERIFY_TOLERANCE = {"float32": 1e-3, "float16": 5e-2}
VERIFY_SEQUENCE = 5  # frames of the tracked file's check: two windows of 4 with keep 2 and the last one


class ExportError(RuntimeError):
    """The scripted module does not reproduce the eager network (or cannot run)."""


@dataclass(frozen=True)
class ExportOptions:
    """What the exported file is and how it is written.

    ``window``: the window length the runner uses and the longest window the module accepts.
    ``height`` / ``width``: fix the input size (frames of any other size are refused), or leave
    both ``None`` for any size. ``half``: store float16 weights (for CUDA; on CPU the file builds
    and loads). ``device``: where the network is scripted and verified (``cpu`` or ``cuda[:i]``;
    the file loads anywhere with ``map_location``). ``verify``: run the check described in the
    module docstring. ``overwrite``: replace an existing file (refused otherwise:
    ``FileExistsError``). ``with_tracker``: network + tracker in one file (module docstring).
    """

    window: int = DEFAULT_WINDOW
    height: int | None = None
    width: int | None = None
    half: bool = False
    device: str = "cpu"
    verify: bool = True
    overwrite: bool = False
    with_tracker: bool = False


def export_checkpoint(
    checkpoint: str | os.PathLike,
    out: str | os.PathLike,
    options: ExportOptions = ExportOptions(),
    tracker_config: TrackerConfigLike = None,
) -> dict[str, Any]:
    """Export the network of a segtrack checkpoint (read by ``load_network``) to ``out``.

    ``tracker_config``: a ``TrackerConfig``, its dict or a YAML path; ``None`` stores the
    checkpoint's tracker config, else ``TrackerConfig()`` (the defaults ``segtrack track`` uses).
    See :func:`export_network` for the returned report.
    """
    net, cfg, ckpt_meta = load_network(checkpoint, map_location="cpu")
    training = training_record(checkpoint, ckpt_meta)
    tracker = resolve_tracker_config(tracker_config, ckpt_meta.get("tracker_config"))
    return export_network(net, cfg, out, options, tracker, training=training)


def export_network(
    net: torch.nn.Module,
    cfg: ModelConfig,
    out: str | os.PathLike,
    options: ExportOptions = ExportOptions(),
    tracker_config: TrackerConfigLike = None,
    training: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Script ``net`` (a ``SegTrackNet`` built from the ``ModelConfig`` ``cfg``) and write ``out``.

    Args:
        options: window, input size, precision, device, verification, overwrite (:class:`ExportOptions`).
        tracker_config: stored as the tracker defaults (``TrackerConfig``, dict, YAML path, or
            ``None`` for ``TrackerConfig()``).
        training: provenance stored under ``"training"`` (checkpoint path, epoch, ...).

    Returns ``{"path", "bytes", "metadata", "verify"}`` where ``verify`` is ``None`` (not asked),
    ``{"ran": True, "frames", "size", "detections", "max_abs_diff", "tolerance"}``, or
    ``{"ran": False, "reason"}`` for a float16 export on CPU (loaded back, not run).
    Raises ``ValueError`` for bad arguments (a fixed size below :func:`minimum_input_side`
    included), ``FileExistsError``, :class:`ExportError` (also when the verification size is below
    that minimum: the check would pass with "0 detections" on a file that can never detect).
    """
    window, height, width, half, device = options.window, options.height, options.width, options.half, options.device
    out_path = Path(out)
    if out_path.exists() and not options.overwrite:
        raise FileExistsError(f"output {out_path} exists; pass --overwrite to replace it")
    if out_path.is_dir():
        raise ValueError(f"--out {out_path} is a folder; expected a file path such as model.pt")
    if not isinstance(window, int) or window < 1:
        raise ValueError(f"--window must be a positive number of frames, got {window!r}")
    if (height is None) != (width is None):
        raise ValueError("--height and --width must be given together (or neither, for any input size)")
    if height is not None and (height < 1 or width < 1):
        raise ValueError(f"--height/--width must be positive, got {height}x{width}")
    check_device(str(device))
    smallest = minimum_input_side(net)
    if height is not None and (height < smallest or width < smallest):
        raise ValueError(
            f"--height/--width {height}x{width}: this network needs at least {smallest}x{smallest} "
            f"({_minimum_reason(net)}); a smaller export could never detect anything"
        )
    tracker = resolve_tracker_config(tracker_config, None)
    keep, offset = default_keep(cfg, window)

    # A private copy: the caller's network keeps its dtype/device.
    net = copy.deepcopy(net).eval().to(device)
    if half:
        net = net.half()
    wrapper = DeployedSegTrack(net, window, height or 0, width or 0)
    module: torch.nn.Module = wrapper
    if options.with_tracker:
        module = TrackedSegTrack(
            wrapper, ScriptedTracker(tracker), window=window, keep=keep, offset=offset,
            min_size=int(cfg.min_size or 0), max_size=int(cfg.max_size or 0), height=height or 0, width=width or 0,
            mask_threshold=0.5, embedding_dim=int(cfg.embedding_dim),
        ).to(device)
    scripted, printed = script_recording_warnings(module)
    dtype = "float16" if half else "float32"
    meta: dict[str, Any] = {
        "format": FORMAT,
        "format_version": TRACKED_FORMAT_VERSION if options.with_tracker else FORMAT_VERSION,
        "contents": NETWORK_AND_TRACKER if options.with_tracker else NETWORK,
        "segtrack_version": __version__,
        "torch_version": torch.__version__,
        "torchvision_version": torchvision.__version__,
        "torchscript": torchscript_note(printed),
        "signature": TRACKED_SIGNATURE if options.with_tracker else SIGNATURE,
        "class_names": [CLASS_NAMES.get(i, "background" if i == 0 else f"class{i}") for i in range(cfg.num_classes)],
        "input": {
            "layout": "TCHW",
            "channels": "RGB",
            "dtypes": ["uint8", "float"],
            "uint8_scale": 1.0 / 255.0,
            "float_range": [0.0, 1.0],
            "normalisation": {"mean": list(IMAGENET_MEAN), "std": list(IMAGENET_STD), "inside_model": True},
            "resize": (
                "resize frames to input_size with cv2.INTER_AREA" if height is not None else
                "frames of any size; the runner resizes with cv2.INTER_AREA by model_config min_size/max_size "
                "(shorter side to min_size unless the longer side exceeds max_size), none when they are null"
            ),
        },
        "input_size": [int(height), int(width)] if height is not None else None,
        "window": window,
        "max_window": window,
        "keep": keep,
        "offset": offset,
        "num_state": wrapper.num_state,
        "dtype": dtype,
        "device": str(device),
        "embedding_dim": int(cfg.embedding_dim),
        "mask_threshold": 0.5,
        "tracker": tracker.to_dict(),
        "model_config": cfg.to_dict(),
        "training": training or {"checkpoint": None},
    }
    if options.with_tracker:
        meta["outputs"] = TRACKED_OUTPUTS
        meta["input"]["resize"] = (
            "inside the file: frames at the source resolution are resized to input_size (or by model_config "
            "min_size/max_size) with an area average in float64 (bilinear when an axis grows); bitwise equal to "
            "segtrack track (cv2.INTER_AREA) when no resize happens, else within one grey level"
        )
    buffer = io.BytesIO()
    with quiet_jit_deprecation():
        torch.jit.save(scripted, buffer, _extra_files={META_FILE: metadata_json(meta)})
    data = buffer.getvalue()
    report: dict[str, Any] | None = None
    if options.verify:
        with quiet_jit_deprecation():
            loaded = torch.jit.load(io.BytesIO(data), map_location=device)
        if half and not str(device).startswith("cuda"):
            # torchvision's CPU nms/roi_align have no float16 kernels: the file loads, it cannot run here.
            report = {"ran": False, "reason": "float16 export verified by loading only (it runs on CUDA)"}
        elif options.with_tracker:
            report = _verify_tracked(module, loaded, net, cfg, height, width)
        else:
            report = _verify(net, loaded, cfg, height, width, window, dtype, device)
    atomic_write_bytes(out_path, data)
    return {"path": str(out_path), "bytes": len(data), "metadata": meta, "verify": report}


def script_recording_warnings(module: torch.nn.Module) -> tuple[torch.jit.ScriptModule, list[str]]:
    """``torch.jit.script(module)`` and the warning lines it printed (``"Category: message"``),
    recorded instead of shown: they go into ``meta.json``."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        scripted = torch.jit.script(module)
    printed = sorted({f"{w.category.__name__}: {w.message}" for w in caught})
    return scripted, printed


def torchscript_note(printed: list[str]) -> dict[str, Any]:
    """``meta.json["torchscript"]``: what scripting printed and how long the file is expected to load."""
    deprecated = any("deprecated" in line for line in printed)
    return {
        "torch_version": torch.__version__,
        "script_warnings": printed,
        "deprecated_upstream": deprecated,
        "expected_to_load": (
            f"with torch / libtorch {torch.__version__.split('+')[0]} (the version that wrote it) and later releases "
            "that still ship torch.jit.load. "
            + ("TorchScript is deprecated upstream (torch.jit.script warns as recorded here) and gets no new features; "
               "no removal release is announced. " if deprecated else "")
            + "Keep the checkpoint and re-export after a torch upgrade, or pin this torch version with the file."
        ),
    }


def minimum_input_side(net: torch.nn.Module) -> int:
    """Smallest frame side (pixels) at which ``net`` (a ``SegTrackNet``) can detect anything.

    The larger of two sizes: the coarsest stride of the feature maps the RoI heads pool from
    (below it every box the heads see is mostly zero padding), and the side of the smallest
    square holding one of the RPN's anchors (no anchor inside the frame: no proposal the network
    was trained to score). Frames of at least this side on both axes pass.
    """
    return max(_coarsest_roi_stride(net), _smallest_anchor_side(net))


def _coarsest_roi_stride(net: torch.nn.Module) -> int:
    scales = [float(s) for s in net.roi_heads.box_roi_pool.scales]
    return int(round(1.0 / min(scales)))


def _smallest_anchor_side(net: torch.nn.Module) -> int:
    generator = net.rpn.anchor_generator
    sides = []
    for sizes, ratios in zip(generator.sizes, generator.aspect_ratios):
        for size in sizes:
            for ratio in ratios:
                # torchvision's AnchorGenerator: height = size * sqrt(ratio), width = size / sqrt(ratio).
                h, w = size * math.sqrt(ratio), size / math.sqrt(ratio)
                sides.append(max(h, w))
    return int(math.ceil(min(sides) - 1e-6))


def _minimum_reason(net: torch.nn.Module) -> str:
    return (f"its RoI heads read features at stride {_coarsest_roi_stride(net)}, its smallest anchor box "
            f"needs {_smallest_anchor_side(net)} px per side")


def _verify_size(net: torch.nn.Module, cfg: ModelConfig, height: int | None, width: int | None) -> tuple[int, int]:
    """The test frames' size: the export's fixed size, else the config's size for ``VERIFY_SIZE``.
    Refused (:class:`ExportError`) below what the network can detect at: random frames at such a
    size give "0 detections", which would pass for a working export."""
    size = (height, width) if height is not None else inference_size(cfg, *VERIFY_SIZE)
    smallest = minimum_input_side(net)
    if min(size) < smallest:
        raise ExportError(
            f"the network cannot detect at the {size[0]}x{size[1]} test size (needs {smallest}x{smallest}: "
            f"{_minimum_reason(net)}); check model_config min_size/max_size"
        )
    return size


def _verify(
    net: torch.nn.Module,
    loaded: torch.jit.ScriptModule,
    cfg: ModelConfig,
    height: int | None,
    width: int | None,
    window: int,
    dtype: str,
    device: str,
) -> dict[str, Any]:
    size = _verify_size(net, cfg, height, width)
    frames = min(VERIFY_FRAMES, window)
    generator = torch.Generator().manual_seed(0)
    images = torch.randint(0, 256, (frames, 3, size[0], size[1]), dtype=torch.uint8, generator=generator)
    try:
        with torch.inference_mode():
            scripted_dets, _ = loaded(images, [], frames)
            eager_dets, _ = net.stream(images.to(device).float().div(255.0).to(getattr(torch, dtype)), [], frames)
    except RuntimeError as err:
        raise ExportError(f"the exported module failed on a {frames}x3x{size[0]}x{size[1]} test window: {err}") from err
    try:
        worst, count = compare_detections(eager_dets, scripted_dets)
    except DetectionMismatch as err:
        raise ExportError(f"the test window: {err}") from None
    tolerance = VERIFY_TOLERANCE[dtype]
    if worst > tolerance:
        raise ExportError(f"the exported module differs from the eager network by {worst:.3g} (> {tolerance})")
    return {"ran": True, "frames": frames, "size": list(size), "detections": count, "max_abs_diff": worst, "tolerance": tolerance}


def _verify_tracked(
    eager: torch.nn.Module,
    loaded: torch.jit.ScriptModule,
    net: torch.nn.Module,
    cfg: ModelConfig,
    height: int | None,
    width: int | None,
) -> dict[str, Any]:
    """Loaded tracked file == the eager tracked module over a short seeded sequence."""
    size = _verify_size(net, cfg, height, width)
    generator = torch.Generator().manual_seed(0)
    frames = torch.randint(0, 256, (VERIFY_SEQUENCE, 3, size[0], size[1]), dtype=torch.uint8, generator=generator)
    device = eager.net.reference.device
    frames = frames.to(device)
    results = []
    try:
        with torch.inference_mode():
            for module in (eager, loaded):
                module.reset()
                out = []
                for i in range(frames.shape[0]):
                    out.extend(module(frames[i : i + 1]))
                out.extend(module.finish())
                module.reset()
                results.append(out)
    except RuntimeError as err:
        raise ExportError(f"the exported tracked module failed on a {VERIFY_SEQUENCE}-frame test sequence: {err}") from err
    expected, got = results
    if [int(r["position"]) for r in got] != list(range(VERIFY_SEQUENCE)) or len(expected) != len(got):
        raise ExportError(f"the exported tracked module emitted frames {[int(r['position']) for r in got]}, "
                          f"expected 0..{VERIFY_SEQUENCE - 1} once each")
    worst = 0.0
    tracks = 0
    for i, (a, b) in enumerate(zip(expected, got)):
        for key in ("track_ids", "classes", "masks"):
            if not torch.equal(a[key], b[key]):
                raise ExportError(f"frame {i} of the test sequence: the exported file's {key} differ from the eager module's")
        tracks += int(a["track_ids"].numel())
        for key in ("boxes", "scores"):
            if a[key].numel():
                worst = max(worst, float((a[key].double() - b[key].double()).abs().max()))
    tolerance = VERIFY_TOLERANCE["float32"]
    if worst > tolerance:
        raise ExportError(f"the exported tracked module differs from the eager one by {worst:.3g} (> {tolerance})")
    return {"ran": True, "frames": VERIFY_SEQUENCE, "size": list(size), "detections": tracks, "tracked_objects": tracks,
            "max_abs_diff": worst, "tolerance": tolerance}
