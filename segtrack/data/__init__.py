"""Data layer: MOTS objects, their text and PNG formats, seqmaps, validation, dataset index,
window dataset.

Everything except the window dataset is torch-free; ``MotsWindowDataset``, ``collate_windows``
and ``WindowAugment`` are imported on first use so that ``segtrack stats`` and the tracker never
import torch.
"""

from __future__ import annotations

import importlib
from typing import Any

from segtrack.data.dataset_index import IMAGE_LAYOUT, MotsDatasetIndex, SequenceInfo
from segtrack.data.errors import DatasetLayoutError, MotsFormatError
from segtrack.data.coco_rle import encode_mask
from segtrack.data.mots_objects import (
    CAR,
    CLASS_IDS,
    CLASS_NAMES,
    IGNORE,
    IGNORE_ID,
    PEDESTRIAN,
    MotsObject,
    MotsSequence,
)
from segtrack.data.mots_txt import read_mots_txt, write_mots_txt
from segtrack.data.png_format import (
    instance_map_from_objects,
    objects_from_instance_map,
    read_instance_map,
    read_instance_png,
    read_png_sequence,
    write_instance_png,
    write_png_sequence,
)
from segtrack.data.seqmap import SeqmapEntry, read_seqmap, write_seqmap
from segtrack.data.validation import validate_sequence

_LAZY = {
    "MotsWindowDataset": "segtrack.data.window_dataset",
    "WindowSpec": "segtrack.data.window_dataset",
    "collate_windows": "segtrack.data.window_dataset",
    "WindowAugment": "segtrack.data.augment",
    "AugmentParams": "segtrack.data.augment",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'segtrack.data' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


__all__ = [
    "AugmentParams",
    "CAR",
    "CLASS_IDS",
    "CLASS_NAMES",
    "DatasetLayoutError",
    "IGNORE",
    "IGNORE_ID",
    "IMAGE_LAYOUT",
    "MotsDatasetIndex",
    "MotsFormatError",
    "MotsObject",
    "MotsSequence",
    "MotsWindowDataset",
    "PEDESTRIAN",
    "SeqmapEntry",
    "SequenceInfo",
    "WindowAugment",
    "WindowSpec",
    "collate_windows",
    "encode_mask",
    "instance_map_from_objects",
    "objects_from_instance_map",
    "read_instance_map",
    "read_instance_png",
    "read_mots_txt",
    "read_png_sequence",
    "read_seqmap",
    "validate_sequence",
    "write_instance_png",
    "write_mots_txt",
    "write_png_sequence",
    "write_seqmap",
]
