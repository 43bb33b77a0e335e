"""``meta.json``: the metadata stored inside an exported TorchScript file (``_extra_files``).

The file is written by :func:`segtrack.deploy.export.export_network` and read with
:func:`read_metadata` (standard library only: a TorchScript file is a zip archive and the extra
file sits at ``<archive>/extra/meta.json``), or by ``torch.jit.load(path, _extra_files=...)``.

Layout (``format_version`` 1: the network; 2: network + tracker, ``--with-tracker``)::

    {"format": "segtrack-torchscript", "format_version": 1 | 2,
     "contents": "network" | "network+tracker",   # absent in files written before version 2
     "segtrack_version": str, "torch_version": str, "torchvision_version": str,
     "torchscript": {"torch_version": str, "script_warnings": [str], "deprecated_upstream": bool,
                     "expected_to_load": str},   # what torch.jit.script printed, how long it loads
     "signature": str,                        # the forward signature (deployed_module.py /
                                              # tracked_module.py)
     "outputs": {...},                        # network + tracker only: each output key's type
     "class_names": ["background", "car", "pedestrian"],   # index = label
     "input": {"layout": "TCHW", "channels": "RGB", "dtypes": ["uint8", "float"],
               "uint8_scale": 1/255, "float_range": [0, 1],
               "normalisation": {"mean": [..3], "std": [..3], "inside_model": true},
               "resize": str},
     "input_size": [H, W] | null,             # null: any size (model_config's min/max rule applies)
     "window": T, "max_window": T, "keep": K, "offset": O,   # the streaming schedule
     "num_state": int, "dtype": "float32" | "float16", "device": str,
     "embedding_dim": int, "mask_threshold": 0.5,
     "tracker": {...},                         # segtrack.tracking.TrackerConfig.to_dict()
     "model_config": {...},                    # segtrack.models.ModelConfig.to_dict()
     "training": {"checkpoint": str | null, "epoch": int, "global_step": int,
                  "hyper_parameters": {...}}}

``tracker`` is the config the network-only runner applies by default, and the config the
network + tracker file's :class:`~segtrack.deploy.scripted_tracker.ScriptedTracker` was built from.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path
from typing import Any

#: Name of the metadata entry in the TorchScript file's ``_extra_files``.
META_FILE = "meta.json"
FORMAT = "segtrack-torchscript"
#: ``format_version`` of a network-only file; a network + tracker file has 2.
FORMAT_VERSION = 1
TRACKED_FORMAT_VERSION = 2
#: ``contents`` of the two kinds of file.
NETWORK = "network"
NETWORK_AND_TRACKER = "network+tracker"

#: Keys :func:`check_metadata` requires (what the standalone runner reads).
REQUIRED_KEYS = (
    "format",
    "format_version",
    "segtrack_version",
    "class_names",
    "input",
    "input_size",
    "window",
    "max_window",
    "keep",
    "offset",
    "dtype",
    "tracker",
    "model_config",
)

SIGNATURE = (
    "forward(frames: Tensor[T,3,H,W] uint8 0..255 or float 0..1 RGB, state: List[Tensor], keep: int) "
    "-> (detections: List[Dict[str, Tensor]] one per frame {boxes f32[N,4] x1y1x2y2, labels i64[N], "
    "scores f32[N], masks f32[N,1,H,W] probabilities, embeddings f32[N,D]}, new_state: List[Tensor]); "
    "state [] for the first window, then the returned state; the returned state is the one after "
    "the first `keep` frames"
)

TRACKED_SIGNATURE = (
    "forward(frames: Tensor[n,3,H,W] uint8 RGB at the source resolution, the next n >= 1 frames of the "
    "sequence) -> List[Dict[str, Tensor]], one dict per frame the schedule has finished (stream order); "
    "finish() -> the same for the frames still buffered (end of the sequence); reset() starts a new sequence "
    "(ids restart at 1). Window, keep and offset of the schedule, the resize and the tracker are inside the file"
)

#: What each dict a network + tracker file returns holds (``meta.json["outputs"]``).
TRACKED_OUTPUTS = {
    "position": "int64 [] 0-based position of the frame among those pushed since reset()",
    "track_ids": "int64 [M] track ids (from 1, never reused in a sequence, never 10000)",
    "classes": "int64 [M] class ids (1 car, 2 pedestrian)",
    "scores": "float32 [M] detection scores",
    "boxes": "float32 [M, 4] x1, y1, x2, y2 at the source resolution",
    "masks": "bool [M, H, W] full-frame masks at the source resolution, disjoint; KITTI MOTS RLE runs down the "
             "columns: masks.transpose(1, 2).contiguous() gives each mask's pixels in that order",
}


class ExportFormatError(ValueError):
    """A file that is not a segtrack TorchScript export, or whose metadata is unusable (names the file)."""


def check_metadata(meta: Any, where: str, contents: str | None = NETWORK) -> dict[str, Any]:
    """Return ``meta`` if it has the layout above and holds ``contents`` (``None``: either kind);
    raise :class:`ExportFormatError` naming ``where``."""
    if not isinstance(meta, dict):
        raise ExportFormatError(f"{where}: {META_FILE} must hold a JSON object, got {type(meta).__name__}")
    if meta.get("format") != FORMAT:
        raise ExportFormatError(f"{where}: {META_FILE} has format {meta.get('format')!r}; expected {FORMAT!r}")
    version = meta.get("format_version")
    if not isinstance(version, int) or version < 1 or version > TRACKED_FORMAT_VERSION:
        raise ExportFormatError(
            f"{where}: {META_FILE} format_version {version!r}; this segtrack reads 1..{TRACKED_FORMAT_VERSION} "
            "(export the checkpoint again with this version)"
        )
    held = meta.get("contents", NETWORK)
    if held not in (NETWORK, NETWORK_AND_TRACKER):
        raise ExportFormatError(f"{where}: {META_FILE} contents {held!r}; expected {NETWORK!r} or {NETWORK_AND_TRACKER!r}")
    if contents is not None and held != contents:
        if held == NETWORK_AND_TRACKER:
            raise ExportFormatError(
                f"{where}: this file holds network + tracker (segtrack export --with-tracker); run it with "
                "python -m segtrack.deploy.run_tracked or deploy/cpp, not as a network"
            )
        raise ExportFormatError(f"{where}: this file holds the network only; expected network + tracker "
                                "(export with segtrack export --with-tracker)")
    missing = [k for k in REQUIRED_KEYS if k not in meta]
    if missing:
        raise ExportFormatError(f"{where}: {META_FILE} lacks {missing}")
    size = meta["input_size"]
    if size is not None and not (
        isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and v > 0 for v in size)
    ):
        raise ExportFormatError(f"{where}: {META_FILE} input_size must be null or [H, W] > 0, got {size!r}")
    for key in ("window", "max_window", "keep"):
        if not isinstance(meta[key], int) or meta[key] < 1:
            raise ExportFormatError(f"{where}: {META_FILE} {key} must be a positive integer, got {meta[key]!r}")
    if meta["dtype"] not in ("float32", "float16"):
        raise ExportFormatError(f"{where}: {META_FILE} dtype must be float32 or float16, got {meta['dtype']!r}")
    return meta


def parse_metadata(text: str | bytes, where: str, contents: str | None = NETWORK) -> dict[str, Any]:
    """Parse and check the JSON text of ``meta.json`` (``where`` names the file in errors;
    ``contents`` as in :func:`check_metadata`)."""
    try:
        meta = json.loads(text)
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ExportFormatError(f"{where}: {META_FILE} is not valid JSON: {err}") from err
    return check_metadata(meta, where, contents)


def read_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """The checked metadata of an exported file of either kind, without loading the model (zip read only)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: exported model not found")
    try:
        with zipfile.ZipFile(path) as archive:
            names = [n for n in archive.namelist() if n.endswith(f"/extra/{META_FILE}")]
            if not names:
                raise ExportFormatError(
                    f"{path}: no extra/{META_FILE} inside (a TorchScript file, but not one written by `segtrack export`)"
                )
            text = archive.read(names[0])
    except zipfile.BadZipFile as err:
        raise ExportFormatError(f"{path}: not a TorchScript file (not a zip archive: {err})") from err
    return parse_metadata(text, str(path), contents=None)


def metadata_json(meta: dict[str, Any]) -> str:
    """Serialise metadata (checked first); non-JSON values in hyper-parameters become strings."""
    check_metadata(meta, "metadata", contents=None)
    return json.dumps(meta, indent=2, sort_keys=True, default=str) + "\n"


def training_record(checkpoint: str | os.PathLike, checkpoint_meta: dict[str, Any]) -> dict[str, Any]:
    """``meta.json["training"]``: where the weights came from (the checkpoint's path, epoch, step and
    hyper-parameters, from ``load_network``'s metadata); the same for every export format."""
    return {
        "checkpoint": str(checkpoint),
        "epoch": checkpoint_meta["epoch"],
        "global_step": checkpoint_meta["global_step"],
        "hyper_parameters": checkpoint_meta["hyper_parameters"],
    }
