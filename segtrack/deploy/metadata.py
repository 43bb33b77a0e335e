"""``meta.json``: the metadata stored inside an exported TorchScript file (``_extra_files``).

The file is written by :func:`segtrack.deploy.export.export_network` and read with
:func:`read_metadata` (standard library only: a TorchScript file is a zip archive and the extra
file sits at ``<archive>/extra/meta.json``), or by ``torch.jit.load(path, _extra_files=...)``.

Layout (``format_version`` 1)::

    {"format": "segtrack-torchscript", "format_version": 1,
     "segtrack_version": str, "torch_version": str, "torchvision_version": str,
     "signature": str,                        # the forward signature (see deployed_module.py)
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
FORMAT_VERSION = 1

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


class ExportFormatError(ValueError):
    """A file that is not a segtrack TorchScript export, or whose metadata is unusable (names the file)."""


def check_metadata(meta: Any, where: str) -> dict[str, Any]:
    """Return ``meta`` if it has the layout above; raise :class:`ExportFormatError` naming ``where``."""
    if not isinstance(meta, dict):
        raise ExportFormatError(f"{where}: {META_FILE} must hold a JSON object, got {type(meta).__name__}")
    if meta.get("format") != FORMAT:
        raise ExportFormatError(f"{where}: {META_FILE} has format {meta.get('format')!r}; expected {FORMAT!r}")
    version = meta.get("format_version")
    if not isinstance(version, int) or version < 1 or version > FORMAT_VERSION:
        raise ExportFormatError(
            f"{where}: {META_FILE} format_version {version!r}; this segtrack reads 1..{FORMAT_VERSION} "
            "(export the checkpoint again with this version)"
        )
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


def parse_metadata(text: str | bytes, where: str) -> dict[str, Any]:
    """Parse and check the JSON text of ``meta.json`` (``where`` names the file in errors)."""
    try:
        meta = json.loads(text)
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ExportFormatError(f"{where}: {META_FILE} is not valid JSON: {err}") from err
    return check_metadata(meta, where)


def read_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """The checked metadata of an exported file, without loading the model (zip read only)."""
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
    return parse_metadata(text, str(path))


def metadata_json(meta: dict[str, Any]) -> str:
    """Serialise metadata (checked first); non-JSON values in hyper-parameters become strings."""
    check_metadata(meta, "metadata")
    return json.dumps(meta, indent=2, sort_keys=True, default=str) + "\n"
