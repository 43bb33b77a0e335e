"""PNG instance maps (KITTI MOTS ``instances/<seq>/<frame:06d>.png``): read and write.

One single-channel 16-bit PNG per frame. Pixel value ``0`` is background, ``10000`` the ignore
region, any other value ``v`` an object with id ``v`` and class ``v // 1000`` (``1`` car,
``2`` pedestrian), as the mots_tools loader reads them. Because the class lives in the value,
only objects whose ``obj_id // 1000 == class_id`` can be written (ground-truth ids are).

Maps convert to and from :class:`~segtrack.data.mots_objects.MotsObject` (COCO RLE), so everything
downstream sees one representation.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Iterable

import numpy as np

from segtrack.data.errors import MotsFormatError
from segtrack.data.coco_rle import encode_mask
from segtrack.data.mots_objects import CLASS_NAMES, IGNORE, IGNORE_ID, MotsObject, MotsSequence
from segtrack.utils.atomic import atomic_write_bytes

_FRAME_FILE = re.compile(r"^(\d+)\.png$")


def read_instance_map(path: str | os.PathLike) -> np.ndarray:
    """Read one PNG instance map as ``uint16 [H, W]`` (8-bit maps are widened)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: instance map not found")
    import cv2  # imported here so that importing segtrack.data stays light

    array = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if array is None:
        raise MotsFormatError(path, None, "cannot decode the file as a PNG image")
    if array.ndim != 2:
        raise MotsFormatError(
            path, None, f"instance map must have one channel, got shape {tuple(array.shape)}"
        )
    if array.dtype not in (np.uint16, np.uint8):
        raise MotsFormatError(path, None, f"instance map must be 8- or 16-bit, got {array.dtype}")
    return array.astype(np.uint16, copy=False)


def objects_from_instance_map(
    array: np.ndarray, frame: int, path: str | os.PathLike | None = None
) -> list[MotsObject]:
    """Objects of one ``[H, W]`` integer map, sorted by id (``path`` only names errors)."""
    if array.ndim != 2:
        raise ValueError(f"instance map must be [H, W], got shape {tuple(array.shape)}")
    height, width = array.shape
    objects: list[MotsObject] = []
    for value in np.unique(array).tolist():
        if value == 0:
            continue
        class_id = value // 1000
        if class_id not in CLASS_NAMES:
            raise MotsFormatError(
                path,
                None,
                f"pixel value {value} gives class {class_id} (= value // 1000); "
                "expected 1 (car), 2 (pedestrian) or 10 (ignore)",
            )
        rle = encode_mask(array == value)
        objects.append(MotsObject(frame, int(value), class_id, height, width, rle))
    return objects


def read_instance_png(path: str | os.PathLike, frame: int | None = None) -> list[MotsObject]:
    """Objects of one PNG map; ``frame`` defaults to the number in the file name (``000042.png``)."""
    path = Path(path)
    if frame is None:
        match = _FRAME_FILE.match(path.name)
        if match is None:
            raise ValueError(f"{path}: cannot take the frame number from the name; expected <frame:06d>.png")
        frame = int(match.group(1))
    return objects_from_instance_map(read_instance_map(path), frame, path)


def instance_map_from_objects(objects: Iterable[MotsObject], height: int, width: int) -> np.ndarray:
    """Paint objects into a ``uint16 [H, W]`` map (0 background). Masks must be disjoint."""
    array = np.zeros((height, width), dtype=np.uint16)
    for obj in objects:
        if (obj.height, obj.width) != (height, width):
            raise ValueError(
                f"frame {obj.frame} object {obj.obj_id}: mask is {obj.height}x{obj.width}, map is {height}x{width}"
            )
        value = IGNORE_ID if obj.class_id == IGNORE and obj.obj_id // 1000 != IGNORE else obj.obj_id
        if not 0 < value <= np.iinfo(np.uint16).max or value // 1000 != obj.class_id:
            raise ValueError(
                f"frame {obj.frame} object {obj.obj_id} (class {obj.class_id}): a PNG map stores the class "
                "as value // 1000, so the id must be class_id * 1000 + instance and below 65536"
            )
        mask = obj.decode().astype(bool)
        clash = array[mask]
        if clash.any():
            other = int(clash[clash > 0][0])
            raise ValueError(f"frame {obj.frame}: masks of objects {other} and {obj.obj_id} overlap")
        array[mask] = value
    return array


def write_instance_png(path: str | os.PathLike, objects: Iterable[MotsObject], height: int, width: int) -> None:
    """Write one frame's objects as a 16-bit PNG map, atomically."""
    import cv2  # as in read_instance_map: importing segtrack.data stays light

    array = instance_map_from_objects(objects, height, width)
    ok, buffer = cv2.imencode(".png", array)
    if not ok:
        raise OSError(f"{path}: PNG encoding failed")
    atomic_write_bytes(path, buffer.tobytes())


def read_png_sequence(directory: str | os.PathLike, name: str | None = None) -> MotsSequence:
    """All ``<frame:06d>.png`` maps of one folder as a :class:`MotsSequence` (frames from names)."""
    directory = Path(directory)
    if not directory.is_dir():
        raise FileNotFoundError(f"{directory}: instance-map folder not found")
    objects: list[MotsObject] = []
    for path in sorted(directory.iterdir()):
        match = _FRAME_FILE.match(path.name)
        if match is None:
            continue
        objects.extend(read_instance_png(path, int(match.group(1))))
    return MotsSequence.from_objects(name or directory.name, objects, path=str(directory))


def write_png_sequence(
    directory: str | os.PathLike,
    seq: MotsSequence,
    num_frames: int | None = None,
    image_size: tuple[int, int] | None = None,
) -> None:
    """Write one map per frame ``0 .. num_frames-1`` (default: last annotated frame + 1).

    Frames without objects get an all-zero map, so the folder lists every frame. ``image_size``
    ``(H, W)`` is needed only when ``seq`` has no object to take it from.
    """
    size = image_size or seq.image_size
    if size is None:
        raise ValueError(f"sequence {seq.name}: no object gives the image size; pass image_size=(H, W)")
    last = max(seq.frames, default=-1)
    count = last + 1 if num_frames is None else num_frames
    if last >= count:
        raise ValueError(f"sequence {seq.name}: frame {last} is beyond num_frames={count}")
    directory = Path(directory)
    for frame in range(count):
        write_instance_png(directory / f"{frame:06d}.png", seq.frames.get(frame, []), size[0], size[1])
