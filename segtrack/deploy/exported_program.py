"""``torch.export`` of the network at a fixed window and input size, saved as one ``.pt2`` file.

    >>> from segtrack.deploy.exported_program import ProgramOptions, export_exported_program
    >>> report = export_exported_program("last.ckpt", "model.pt2", ProgramOptions(window=4, height=128, width=256))
    >>> from segtrack.deploy.exported_program import load_exported_program
    >>> model, meta = load_exported_program("model.pt2")
    >>> detections, state = model.stream(frames_uint8_T_3_H_W, [], meta["keep"])

What is an ExportedProgram and what is not
------------------------------------------
``torch.export`` traces with symbolic shapes and refuses a Python branch, loop count or slice
bound that depends on tensor *values*. The network has four such places, all after the RPN head
(found with ``torch.export.draft_export`` of the whole ``SegTrackNet.stream``, torch 2.14):

1. RPN proposal filtering (torchvision ``RegionProposalNetwork.filter_proposals``):
   ``remove_small_boxes`` and the score threshold keep a value-dependent number of boxes, and
   ``batched_nms`` then branches on that number (``boxes.numel() == 0`` / ``> 4000``); NMS itself
   returns a value-dependent count.
2. The same in the box head's post-processing (torchvision ``postprocess_detections``).
3. ``PyramidRoIAlign``: ``if idx.numel() > 0`` per FPN level (how many RoIs fall on a level).
4. ``paste_masks``: a Python loop over the detections whose pixel bounds are read from the box
   coordinates (``float(box)``): the trace would freeze the example's boxes into the graph.

So the file holds two parts that run one after the other:

- **ExportedProgram** (``torch.export``, the ``.pt2``'s program "model"): :class:`DenseStage`,
  everything with shapes fixed by the window and input size: normalisation (and resize, when
  the model config has one) and padding, the backbone, the temporal module with its recurrent
  state as tensors in and out, and the RPN head (objectness and box deltas on every level).
- **TorchScript** (``torch.jit.script`` of :class:`DetectionTail`, stored inside the same file
  as the extra file ``tail.torchscript.b64``): anchors, proposal decoding, filtering and NMS,
  the RoI heads (box, mask, association) and mask pasting: the value-dependent part.

:class:`ExportedSegTrack` joins them behind ``stream(frames, state, keep)``, the signature of
the TorchScript export (:mod:`segtrack.deploy.deployed_module`); ``meta.json`` (extra file)
describes the file. The file runs with torch and torchvision alone (the recipe is in
docs/deploy.md); :func:`load_exported_program` adds the archive checks and imports no segtrack
model code.

Fixed at export: the window length ``T`` (the Bi-ConvLSTM's loop over frames is unrolled), the
frame size ``H x W``, ``keep`` (the frame after which the returned state is taken) and float32.
Windows of another length are refused with an error.
"""

from __future__ import annotations

import base64
import copy
import io
import json
import os
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Tuple

import torch
import torchvision
from torch import Tensor, nn
from torchvision.models.detection.image_list import ImageList
from torchvision.models.detection.rpn import concat_box_prediction_layers

from segtrack import __version__
from segtrack.deploy.compare import DetectionMismatch, compare_detections
from segtrack.deploy.load import quiet_jit_deprecation
from segtrack.deploy.metadata import training_record
from segtrack.pipeline import default_keep, resolve_tracker_config
from segtrack.utils.atomic import atomic_write_bytes

#: Extra files inside the ``.pt2`` archive (``<archive>/extra/<name>``).
META_FILE = "meta.json"
TAIL_FILE = "tail.torchscript.b64"
FORMAT = "segtrack-exported-program"
FORMAT_VERSION = 1
#: Largest difference allowed between the loaded file and the eager network on the check window.
VERIFY_TOLERANCE = 1e-4
VERIFY_FRAMES_SEED = 0

SIGNATURE = (
    "ExportedSegTrack.stream(frames: Tensor[T,3,H,W] uint8 0..255 or float 0..1 RGB, T and HxW as exported, "
    "state: List[Tensor] ([] first), keep: int (as exported)) -> (detections: List[Dict[str, Tensor]] one per "
    "frame {boxes f32[N,4], labels i64[N], scores f32[N], masks f32[N,1,H,W], embeddings f32[N,D]}, "
    "new_state: List[Tensor]); dense part: exported program 'model' (frames f32, *state) -> (padded frames, "
    "features[L], objectness[L], box_deltas[L], state[S]); tail: TorchScript forward(padded, features, "
    "objectness, box_deltas) -> detections"
)


class ExportedProgramError(RuntimeError):
    """The exported program cannot be built, or does not reproduce the eager network."""


class ProgramFormatError(ValueError):
    """A file that is not a segtrack ``.pt2`` export, or one that is damaged (names the file)."""


@dataclass(frozen=True)
class ProgramOptions:
    """What the ``.pt2`` file is and how it is written.

    ``window``: the (only) window length ``T`` the file takes. ``height`` / ``width``: the only
    frame size (required: the program's shapes are fixed). ``keep``: frames after which the
    returned state is taken (``None``: the model config's streaming rule,
    ``pipeline.default_keep``). ``verify``: load the written bytes back and compare with the
    eager network on one window. ``overwrite``: replace an existing file (else
    ``FileExistsError``).
    """

    window: int = 4
    height: int = 128
    width: int = 256
    keep: int | None = None
    verify: bool = True
    overwrite: bool = False


class DenseStage(nn.Module):
    """The exported part: frames + state -> padded frames, features, RPN head outputs, new state.

    ``forward(frames: Float[T, 3, H, W] in [0, 1], *state: Float[1, hidden, h_l, w_l])`` returns
    ``(padded [T, 3, H', W'] normalised, features (one [T, C, h_l, w_l] per level), objectness
    (one [T, A, h_l, w_l] per level), box_deltas (one [T, 4A, h_l, w_l] per level), new_state)``.
    ``state`` holds ``num_state`` tensors (zeros for the first window). ``keep`` is fixed.
    """

    def __init__(self, net: nn.Module, keep: int) -> None:
        super().__init__()
        self.transform = net.transform
        self.backbone = net.backbone
        self.temporal = net.temporal
        self.rpn_head = net.rpn.head
        self.level_names: List[str] = list(net.level_names)
        self.state_per_level = int(net.state_per_level)
        self.keep = int(keep)

    def forward(self, frames: Tensor, *state: Tensor) -> Tuple[Tensor, List[Tensor], List[Tensor], List[Tensor], List[Tensor]]:
        image_list, _ = self.transform(frames, None)
        features = self.backbone(image_list.tensors)
        levels: List[Tensor] = []
        new_state: List[Tensor] = []
        k = self.state_per_level
        for i, name in enumerate(self.level_names):
            y, s = self.temporal(features[name], list(state[i * k : (i + 1) * k]), self.keep)
            levels.append(y)
            new_state.extend(s)
        objectness, deltas = self.rpn_head(levels)
        return image_list.tensors, levels, list(objectness), list(deltas), new_state


class _HeadInExportedProgram(nn.Module):
    """Stands in for the RPN head inside :class:`DetectionTail`: the head's outputs come from the
    exported program, so the tail never calls it (TorchScript still compiles the RPN's forward)."""

    def forward(self, x: List[Tensor]) -> Tuple[List[Tensor], List[Tensor]]:
        raise RuntimeError("segtrack exported program: the RPN head runs in the exported program, not in the tail")


class DetectionTail(nn.Module):
    """The TorchScript part: RPN head outputs + features -> per-frame detections (eval only).

    ``forward(padded, features, objectness, box_deltas)`` (lists in level order, as
    :class:`DenseStage` returns them) -> one dict per frame, as ``SegTrackNet.stream``. The
    arithmetic is torchvision's ``RegionProposalNetwork.forward`` (eval) after the head, then the
    network's RoI heads and ``SegTrackTransform.postprocess``.
    """

    def __init__(self, net: nn.Module, height: int, width: int) -> None:
        super().__init__()
        rpn = copy.deepcopy(net.rpn)
        rpn.head = _HeadInExportedProgram()
        self.rpn = rpn
        self.roi_heads = net.roi_heads
        self.transform = net.transform
        self.level_names: List[str] = list(net.level_names)
        self.height = int(height)
        self.width = int(width)
        resized = net.transform.resized_size(int(height), int(width))
        self.resized_height = int(resized[0])
        self.resized_width = int(resized[1])

    def forward(
        self, padded: Tensor, features: List[Tensor], objectness: List[Tensor], box_deltas: List[Tensor]
    ) -> List[Dict[str, Tensor]]:
        sizes: List[Tuple[int, int]] = [(self.resized_height, self.resized_width) for _ in range(padded.shape[0])]
        images = ImageList(padded, sizes)
        anchors = self.rpn.anchor_generator(images, features)
        num_anchors_per_level = [o.shape[1] * o.shape[2] * o.shape[3] for o in objectness]
        scores, deltas = concat_box_prediction_layers(objectness, box_deltas)
        proposals = self.rpn.box_coder.decode(deltas, anchors).view(len(anchors), -1, 4)
        boxes, _ = self.rpn.filter_proposals(proposals, scores, sizes, num_anchors_per_level)
        named: Dict[str, Tensor] = {}
        for name, f in zip(self.level_names, features):
            named[name] = f
        detections, _ = self.roi_heads(named, boxes, sizes, None, padded)
        return self.transform.postprocess(detections, sizes, (self.height, self.width))


class ExportedSegTrack:
    """A loaded ``.pt2`` export: ``stream(frames, state, keep) -> (detections, new_state)``.

    ``program``: the exported program's module (:class:`DenseStage`'s graph);
    ``tail``: the scripted :class:`DetectionTail`; ``meta``: the file's ``meta.json``.
    ``frames`` are ``uint8`` 0..255 (divided by 255 as the inference runner does) or float
    0..1, exactly ``window`` frames of ``height x width``; ``keep`` must equal the export's.
    Bad input raises ``ValueError`` naming what was expected.
    """

    def __init__(self, program: nn.Module, tail: torch.jit.ScriptModule, meta: Dict[str, Any]) -> None:
        self.program = program
        self.tail = tail
        self.meta = meta
        self.window = int(meta["window"])
        self.max_window = self.window
        self.height, self.width = (int(v) for v in meta["input_size"])
        self.keep = int(meta["keep"])
        self.num_state = int(meta["num_state"])
        self.embedding_dim = int(meta["embedding_dim"])
        self.state_shapes = [tuple(s) for s in meta["state_shapes"]]

    def __call__(self, frames: Tensor, state: List[Tensor], keep: int) -> Tuple[List[Dict[str, Tensor]], List[Tensor]]:
        return self.stream(frames, state, keep)

    def stream(self, frames: Tensor, state: List[Tensor], keep: int) -> Tuple[List[Dict[str, Tensor]], List[Tensor]]:
        images = self.prepare(frames)
        if keep != self.keep:
            raise ValueError(f"segtrack exported program: this file was exported with keep={self.keep}; got keep={keep}")
        if len(state) == 0:
            state = [torch.zeros(s, dtype=images.dtype, device=images.device) for s in self.state_shapes]
        if len(state) != self.num_state or any(tuple(s.shape) != e for s, e in zip(state, self.state_shapes)):
            raise ValueError(
                f"segtrack exported program: state must be [] (first window) or the {self.num_state} tensors the "
                f"previous call returned (shapes {self.state_shapes}); got {[tuple(s.shape) for s in state]}"
            )
        padded, features, objectness, deltas, new_state = self.program(images, *state)
        detections = self.tail(padded, list(features), list(objectness), list(deltas))
        return detections, list(new_state)

    def prepare(self, frames: Tensor) -> Tensor:
        """Check one window and return it as float32 in [0, 1]."""
        expected = (self.window, 3, self.height, self.width)
        if frames.dim() != 4 or tuple(frames.shape) != expected:
            raise ValueError(
                f"segtrack exported program: frames must be [T, 3, H, W] = {list(expected)} (the exported window and "
                f"size; a shorter window needs the TorchScript export); got {list(frames.shape)}"
            )
        if frames.dtype == torch.uint8:
            return frames.float().div(255.0)
        if frames.dtype != torch.float32:
            raise ValueError(f"segtrack exported program: frames must be uint8 or float32; got {frames.dtype}")
        return frames


def export_exported_program(
    checkpoint: str | os.PathLike,
    out_path: str | os.PathLike,
    options: ProgramOptions = ProgramOptions(),
    tracker_config: Any = None,
) -> Dict[str, Any]:
    """Export the network of a segtrack checkpoint (read by ``load_network``) to ``out_path`` (``.pt2``).

    ``tracker_config``: as :func:`segtrack.deploy.export.export_checkpoint` (``None``: the
    checkpoint's, else the defaults). Returns the report of :func:`export_network_program`.
    """
    # Lazy, as in export_network_program: loading a .pt2 must not import the network code.
    from segtrack.models.checkpoint import load_network

    net, cfg, ckpt_meta = load_network(checkpoint, map_location="cpu")
    training = training_record(checkpoint, ckpt_meta)
    tracker = tracker_config if tracker_config is not None else ckpt_meta.get("tracker_config")
    return export_network_program(net, cfg, out_path, options, tracker, training)


def export_network_program(
    net: nn.Module,
    cfg: Any,
    out_path: str | os.PathLike,
    options: ProgramOptions = ProgramOptions(),
    tracker_config: Any = None,
    training: Dict[str, Any] | None = None,
) -> Dict[str, Any]:
    """``torch.export`` :class:`DenseStage`, script :class:`DetectionTail`, write one ``.pt2`` atomically.

    ``net``: a ``SegTrackNet`` built from the ``ModelConfig`` ``cfg`` (not modified: a copy is
    exported). Returns ``{"path", "bytes", "metadata", "verify", "exported", "scripted"}`` where
    ``verify`` is ``None`` (not asked) or ``{"frames", "size", "detections", "max_abs_diff",
    "tolerance"}``. Raises ``ValueError`` (bad options), ``FileExistsError``,
    :class:`ExportedProgramError` (``torch.export`` failed, or the loaded file differs from eager).
    """
    # Lazy: segtrack.deploy.export imports the network code, which loading a .pt2 must not need.
    from segtrack.deploy.export import minimum_input_side

    out = Path(out_path)
    if out.exists() and not options.overwrite:
        raise FileExistsError(f"output {out} exists; pass --overwrite to replace it")
    if out.is_dir():
        raise ValueError(f"--out {out} is a folder; expected a file path such as model.pt2")
    window, height, width = options.window, options.height, options.width
    for name, value in (("--window", window), ("--height", height), ("--width", width)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    smallest = minimum_input_side(net)
    if height < smallest or width < smallest:
        raise ValueError(f"--height/--width {height}x{width}: this network needs at least {smallest}x{smallest}")
    keep = default_keep(cfg, window)[0] if options.keep is None else options.keep
    if not 1 <= keep <= window:
        raise ValueError(f"--keep must lie in 1..{window} (the window), got {keep}")
    tracker = resolve_tracker_config(tracker_config, None)

    net = copy.deepcopy(net).float().cpu().eval()
    dense = DenseStage(net, keep).eval()
    state = _initial_state(net, height, width)
    frames = torch.rand((window, 3, height, width), generator=torch.Generator().manual_seed(VERIFY_FRAMES_SEED))
    try:
        with torch.no_grad():
            program = torch.export.export(dense, (frames, *state))
    except Exception as err:  # torch.export raises many types (UserError, GuardOnDataDependentSymNode, ...)
        raise ExportedProgramError(f"torch.export of the dense stage failed: {type(err).__name__}: {err}") from err
    tail_buffer = io.BytesIO()
    with quiet_jit_deprecation():
        torch.jit.save(torch.jit.script(DetectionTail(net, height, width).eval()), tail_buffer)
    meta: Dict[str, Any] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "segtrack_version": __version__,
        "torch_version": torch.__version__,
        "torchvision_version": torchvision.__version__,
        "signature": SIGNATURE,
        "parts": {
            "exported_program": "normalise/resize/pad, backbone, temporal module (state in/out), RPN head",
            "torchscript": "anchors, proposal decoding/filtering/NMS, RoI heads (box, mask, association), mask pasting",
        },
        "input": {"layout": "TCHW", "channels": "RGB", "dtypes": ["uint8", "float32"], "uint8_scale": 1.0 / 255.0,
                  "float_range": [0.0, 1.0], "resize": "resize frames to input_size with cv2.INTER_AREA"},
        "input_size": [height, width],
        "window": window,
        "keep": keep,
        "num_state": len(state),
        "state_shapes": [list(s.shape) for s in state],
        "level_names": list(net.level_names),
        "dtype": "float32",
        "embedding_dim": int(cfg.embedding_dim),
        "mask_threshold": 0.5,
        "tracker": tracker.to_dict(),
        "model_config": cfg.to_dict(),
        "training": training or {"checkpoint": None},
    }
    extra = {
        META_FILE: json.dumps(meta, indent=2, sort_keys=True, default=str) + "\n",
        TAIL_FILE: base64.b64encode(tail_buffer.getvalue()).decode("ascii"),
    }
    # The example window would be saved too (22 MB at 375x1242, T=4), and loaded by torch.export.load
    # with a pickle fallback; the file needs neither.
    program.example_inputs = None
    buffer = io.BytesIO()
    torch.export.save(program, buffer, extra_files=extra)
    data = buffer.getvalue()
    report = _verify(net, data, frames, keep) if options.verify else None
    atomic_write_bytes(out, data)
    return {"path": str(out), "bytes": len(data), "metadata": meta, "verify": report,
            "exported": meta["parts"]["exported_program"], "scripted": meta["parts"]["torchscript"]}


def load_exported_program(path: str | os.PathLike) -> Tuple[ExportedSegTrack, Dict[str, Any]]:
    """``(model, meta)`` of a ``.pt2`` written by :func:`export_network_program` (CPU, float32).

    Before ``torch.export.load`` runs, the archive is checked: it must be a zip holding
    ``extra/meta.json`` of this format and no pickled payload (``torch.export.load`` would
    unpickle such entries with ``weights_only=False``; a file this module writes has none).
    Raises ``FileNotFoundError`` or :class:`ProgramFormatError` naming the file.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: exported program not found")
    meta = _check_archive(path)
    extra = {META_FILE: "", TAIL_FILE: ""}
    try:
        program = torch.export.load(str(path), extra_files=extra)
    except Exception as err:  # a damaged archive raises RuntimeError, KeyError, json errors, ...
        raise ProgramFormatError(f"{path}: not a loadable exported program ({type(err).__name__}: {err})") from err
    try:
        with quiet_jit_deprecation():
            tail = torch.jit.load(io.BytesIO(base64.b64decode(extra[TAIL_FILE], validate=True)), map_location="cpu")
    except (ValueError, RuntimeError) as err:
        raise ProgramFormatError(f"{path}: damaged {TAIL_FILE}: {err}") from err
    return ExportedSegTrack(program.module(), tail.eval(), meta), meta


def _check_archive(path: Path) -> Dict[str, Any]:
    """The file's checked ``meta.json``; refuses a non-zip, a CRC failure, other formats, pickled payloads."""
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
            metas = [n for n in names if n.endswith(f"extra/{META_FILE}")]
            if not metas:
                raise ProgramFormatError(f"{path}: no extra/{META_FILE} inside (not a .pt2 written by segtrack)")
            bad = archive.testzip()
            if bad is not None:
                raise ProgramFormatError(f"{path}: archive member {bad} fails its CRC check (damaged file)")
            try:
                meta = json.loads(archive.read(metas[0]))
            except ValueError as err:
                raise ProgramFormatError(f"{path}: {META_FILE} is not valid JSON: {err}") from err
            version = meta.get("format_version") if isinstance(meta, dict) else None
            if not isinstance(meta, dict) or meta.get("format") != FORMAT or not isinstance(version, int) or not 1 <= version <= FORMAT_VERSION:
                found = (meta.get("format"), version) if isinstance(meta, dict) else (type(meta).__name__, None)
                raise ProgramFormatError(
                    f"{path}: {META_FILE} says format {found[0]!r} version {found[1]!r}; expected {FORMAT!r} "
                    f"1..{FORMAT_VERSION} (export the checkpoint again with this segtrack)"
                )
            for name in names:
                if name.endswith(".json") and ("/weights/" in name or "/constants/" in name):
                    config = json.loads(archive.read(name))
                    for key, entry in config.get("config", {}).items():
                        if entry.get("use_pickle") or not str(entry.get("path_name", "")).startswith(("weight", "tensor")):
                            raise ProgramFormatError(
                                f"{path}: {name} stores {key!r} as a pickled object; refused (segtrack writes raw tensors)"
                            )
    except zipfile.BadZipFile as err:
        raise ProgramFormatError(f"{path}: not a .pt2 archive (not a zip file: {err})") from err
    return meta


def _initial_state(net: nn.Module, height: int, width: int) -> List[Tensor]:
    """Zeros of the shapes the temporal module returns for frames of this size (the first window's state)."""
    with torch.no_grad():
        image_list, _ = net.transform(torch.zeros((1, 3, height, width)), None)
        features = net.backbone(image_list.tensors)
        state: List[Tensor] = []
        for name in net.level_names:
            _, s = net.temporal(features[name], [], 1)
            state.extend(torch.zeros_like(t) for t in s)
    return state


def _verify(net: nn.Module, data: bytes, frames: Tensor, keep: int) -> Dict[str, Any]:
    """Load ``data`` back and compare with ``net.stream`` on one window (uint8 frames, zero state)."""
    uint8 = (frames * 255).round().to(torch.uint8)
    with tempfile.TemporaryDirectory(prefix="segtrack-pt2-") as tmp:
        file = Path(tmp) / "check.pt2"
        file.write_bytes(data)
        model, _ = load_exported_program(file)
        with torch.no_grad():
            got, got_state = model.stream(uint8, [], keep)
            want, want_state = net.stream(uint8.float().div(255.0), [], keep)
    try:
        worst, count = compare_detections(want, got, "the exported program")
    except DetectionMismatch as err:
        raise ExportedProgramError(str(err)) from None
    for a, b in zip(want_state, got_state):
        worst = max(worst, float((a - b).abs().max()))
    if worst > VERIFY_TOLERANCE:
        raise ExportedProgramError(f"the exported program differs from the eager network by {worst:.3g} (> {VERIFY_TOLERANCE})")
    return {"frames": int(frames.shape[0]), "size": list(frames.shape[2:]), "detections": count,
            "max_abs_diff": worst, "tolerance": VERIFY_TOLERANCE}
