"""Writing a built-in dataset in the KITTI MOTS layout (see docs/architecture.md).

    ROOT/image_02/<seq>/<frame:06d>.png   RGB frames (stored BGR by OpenCV, as KITTI's PNGs)
    ROOT/instances_txt/<seq>.txt          annotations, 0-based frames
    ROOT/seqmaps/<split>.seqmap           `<seq> empty <first> <last>`
    ROOT/synth.json, ROOT/README.md       how the data was made (parameters, seed)

The functions here write into a directory that :func:`segtrack.utils.atomic.atomic_directory`
is building, so single files need no atomic rename of their own: the whole folder appears at once.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Iterable

import cv2
import numpy as np

from segtrack.data import MotsObject, SeqmapEntry, encode_mask, write_mots_txt, write_seqmap
from segtrack.utils.atomic import atomic_write_text

FORMAT_VERSION = 1


def write_frame(root: Path, sequence: str, frame: int, rgb: np.ndarray) -> Path:
    """Write ``rgb uint8 [H, W, 3]`` as ``image_02/<sequence>/<frame:06d>.png``."""
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"write_frame: expected uint8 [H, W, 3] RGB, got {rgb.dtype} {tuple(rgb.shape)}")
    path = root / "image_02" / sequence / f"{frame:06d}.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    # Level 1: files ~10 % larger than level 9 but several times faster to write.
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise OSError(f"{path}: PNG encoding failed")
    path.write_bytes(buf.tobytes())
    return path


def objects_from_idmap(
    frame: int, idmap: np.ndarray, index_to_obj: dict[int, tuple[int, int]], min_area: int = 1
) -> list[MotsObject]:
    """Turn a per-pixel index map into MOTS objects, one per index present with ``>= min_area`` px.

    ``idmap`` is ``int [H, W]`` with 0 for background and ``k`` for the object
    ``index_to_obj[k] = (obj_id, class_id)``. The masks are disjoint by construction. Objects come
    out sorted by ``obj_id`` (the ignore region, 10000, last), so files are byte-stable.
    """
    h, w = idmap.shape
    counts = np.bincount(idmap.ravel(), minlength=max(index_to_obj, default=0) + 1)
    found = []
    for k, (obj_id, class_id) in index_to_obj.items():
        if k < len(counts) and counts[k] >= min_area:
            found.append((obj_id, class_id, k))
    found.sort()
    return [MotsObject(frame, obj_id, class_id, h, w, encode_mask(idmap == k)) for obj_id, class_id, k in found]


def write_annotations(root: Path, sequence: str, objects: Iterable[MotsObject]) -> Path:
    path = root / "instances_txt" / f"{sequence}.txt"
    write_mots_txt(path, objects)
    return path


def write_seqmaps(root: Path, splits: dict[str, list[SeqmapEntry]]) -> None:
    """Write ``seqmaps/<split>.seqmap`` for every non-empty split (an empty seqmap is invalid)."""
    for split, entries in splits.items():
        if entries:
            write_seqmap(root / "seqmaps" / f"{split}.seqmap", entries)


def write_metadata(root: Path, meta: dict[str, Any], readme: str) -> None:
    """``synth.json`` (sorted keys, no timestamps: same seed, same bytes) and ``README.md``."""
    payload = {"format_version": FORMAT_VERSION, **meta}
    atomic_write_text(root / "synth.json", json.dumps(payload, indent=2, sort_keys=True) + "\n")
    atomic_write_text(root / "README.md", readme)
