"""COCO run-length encoded masks through pycocotools: encode, decode, count pixels.

A mask is a pycocotools RLE dict ``{"size": [H, W], "counts": bytes}``; pixels run in column-major
order, as pycocotools writes them. pycocotools trusts its input: strings read from files are
checked first (:mod:`segtrack.data.rle_counts`).
"""

from __future__ import annotations

import warnings

import numpy as np
from pycocotools import mask as mask_utils

# pycocotools 2.0.11 under NumPy 2 overflows in ``area`` for lists of 256 RLEs or more.
_AREA_CHUNK = 255


def rle_areas(rles: list[dict]) -> np.ndarray:
    """``int64[N]`` pixel counts of pycocotools RLE dicts (no decoding)."""
    if not rles:
        return np.zeros(0, dtype=np.int64)
    parts = [mask_utils.area(rles[i : i + _AREA_CHUNK]) for i in range(0, len(rles), _AREA_CHUNK)]
    return np.concatenate(parts).astype(np.int64)


def decode_rles(rles: list[dict]) -> np.ndarray:
    """Decode pycocotools RLE dicts of one size to ``uint8 [H, W, N]`` (Fortran order)."""
    with warnings.catch_warnings():
        # pycocotools 2.0.11 passes copy=False to NumPy 2 on every decode; the warning is noise.
        warnings.filterwarnings("ignore", message="__array__ implementation", category=DeprecationWarning)
        return mask_utils.decode(rles)


def encode_mask(mask: np.ndarray) -> str:
    """Encode a ``[H, W]`` binary mask as a COCO compressed RLE counts string."""
    if mask.ndim != 2:
        raise ValueError(f"encode_mask expects a [H, W] mask, got shape {tuple(mask.shape)}")
    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    return rle["counts"].decode("ascii")
