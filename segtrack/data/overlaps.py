"""Which masks of one frame overlap: the pairs of object ids, for an error message.

The official evaluators reject overlapping masks in a frame. :func:`validate_sequence` finds a
frame that has them with one sort over the whole sequence; this names the objects.
"""

from __future__ import annotations

from pycocotools import mask as mask_utils

from segtrack.data.coco_rle import rle_areas
from segtrack.data.mots_objects import MotsObject


def find_overlaps(objects: list[MotsObject]) -> list[tuple[int, int]]:
    """Pairs of object ids whose masks share at least one pixel (empty list if disjoint).

    The RLE strings must be well formed (pycocotools reads them).
    """
    if len(objects) < 2:
        return []
    rles = [o.rle_dict for o in objects]
    # Disjoint masks: area of the union equals the summed areas (one C call, no decoding).
    union = mask_utils.merge(rles, intersect=False)
    if int(mask_utils.area(union)) == int(rle_areas(rles).sum()):
        return []
    ious = mask_utils.iou(rles, rles, [0] * len(rles))
    pairs: list[tuple[int, int]] = []
    for i in range(len(objects)):
        for j in range(i + 1, len(objects)):
            if ious[i, j] > 0:
                pairs.append((objects[i].obj_id, objects[j].obj_id))
    return pairs
