"""Data layer: MOTS text and PNG formats, seqmaps, validation, dataset index, window dataset."""

from segtrack.data.errors import DatasetLayoutError, MotsFormatError
from segtrack.data.mots_txt import (
    CAR,
    CLASS_IDS,
    CLASS_NAMES,
    IGNORE,
    IGNORE_ID,
    PEDESTRIAN,
    MotsObject,
    MotsSequence,
    encode_mask,
    read_mots_txt,
    write_mots_txt,
)
from segtrack.data.seqmap import SeqmapEntry, read_seqmap, write_seqmap

__all__ = [
    "CAR",
    "CLASS_IDS",
    "CLASS_NAMES",
    "DatasetLayoutError",
    "IGNORE",
    "IGNORE_ID",
    "MotsFormatError",
    "MotsObject",
    "MotsSequence",
    "PEDESTRIAN",
    "SeqmapEntry",
    "encode_mask",
    "read_mots_txt",
    "read_seqmap",
    "write_mots_txt",
    "write_seqmap",
]
