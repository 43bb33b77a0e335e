"""MOTS objects in memory: class ids, one object in one frame, and a sequence of them.

``object_id = class_id * 1000 + instance`` in ground truth; ``10000`` (class 10) is the ignore
region. Result files may use any positive id; the class is always its own field. Frames are
0-based in memory whatever the file's numbering. Masks stay COCO RLE counts strings until
something needs pixels (:meth:`MotsObject.decode`).

Both file formats (:mod:`segtrack.data.mots_txt`, :mod:`segtrack.data.png_format`) read into and
write from these types, so everything downstream sees one representation.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Iterable, Iterator

import numpy as np
from pycocotools import mask as mask_utils

from segtrack.data.coco_rle import decode_rles

CAR = 1
PEDESTRIAN = 2
IGNORE = 10
CLASS_NAMES: dict[int, str] = {CAR: "car", PEDESTRIAN: "pedestrian", IGNORE: "ignore"}
CLASS_IDS: dict[str, int] = {name: cid for cid, name in CLASS_NAMES.items()}
IGNORE_ID = 10000


@dataclass(frozen=True)
class MotsObject:
    """One object (or the ignore region) in one frame. ``frame`` is 0-based."""

    frame: int
    obj_id: int
    class_id: int
    height: int
    width: int
    rle: str

    @property
    def rle_dict(self) -> dict:
        """The mask as a pycocotools RLE dict."""
        return {"size": [self.height, self.width], "counts": self.rle.encode("ascii")}

    def decode(self) -> np.ndarray:
        """The mask as a ``uint8 [H, W]`` array of 0/1."""
        return decode_rles([self.rle_dict])[:, :, 0]

    def area(self) -> int:
        return int(mask_utils.area(self.rle_dict))

    def bbox_xywh(self) -> tuple[float, float, float, float]:
        """Tight box ``(x, y, w, h)`` in pixels; zeros for an empty mask."""
        x, y, w, h = mask_utils.toBbox(self.rle_dict).tolist()
        return (x, y, w, h)

    @property
    def is_ignore(self) -> bool:
        return self.class_id == IGNORE


@dataclass
class MotsSequence:
    """All objects of one sequence, grouped by 0-based frame."""

    name: str
    frames: dict[int, list[MotsObject]] = field(default_factory=dict)
    path: str | None = None

    @classmethod
    def from_objects(cls, name: str, objects: Iterable[MotsObject], path: str | None = None) -> "MotsSequence":
        grouped: dict[int, list[MotsObject]] = defaultdict(list)
        for obj in objects:
            grouped[obj.frame].append(obj)
        return cls(name=name, frames=dict(sorted(grouped.items())), path=path)

    def objects(self) -> Iterator[MotsObject]:
        for frame in sorted(self.frames):
            yield from self.frames[frame]

    def __len__(self) -> int:
        """Number of object lines (ignore regions included)."""
        return sum(len(objs) for objs in self.frames.values())

    @property
    def image_size(self) -> tuple[int, int] | None:
        """``(height, width)`` of the first object, or ``None`` for an empty sequence."""
        for objs in self.frames.values():
            if objs:
                return (objs[0].height, objs[0].width)
        return None

    def track_ids(self, class_id: int | None = None) -> set[int]:
        return {o.obj_id for o in self.objects() if class_id is None or o.class_id == class_id}
