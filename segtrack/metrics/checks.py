"""Input checks before evaluation; each problem raises MotsFormatError naming file, line, frame, ids.

The official evaluators refuse overlapping masks and duplicate ids within a frame, and frames past
the sequence length; so does segtrack, with the place of the problem in the message. RLE strings
are checked in bulk (:mod:`segtrack.metrics.rle_check`) because pycocotools trusts them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pycocotools import mask as mask_utils

from segtrack.data import MotsFormatError, MotsSequence
from segtrack.data.validation import find_overlaps
from segtrack.metrics.rle_check import rle_totals


def _line_of(seq: MotsSequence, frame: int, obj_id: int, frame_base: int) -> int | None:
    """Line of ``(frame, obj_id)`` in the sequence's file, found only when reporting an error."""
    if not seq.path or not Path(seq.path).is_file():
        return None
    want = (str(frame + frame_base), str(obj_id))
    with open(seq.path, encoding="utf-8") as handle:
        for line_no, text in enumerate(handle, start=1):
            parts = text.split(maxsplit=2)
            if len(parts) >= 2 and (parts[0], parts[1]) == want:
                return line_no
    return None


def _where(seq: MotsSequence, role: str) -> str:
    return seq.path or f"<{role} sequence {seq.name}>"


def check_sequence(
    seq: MotsSequence,
    num_timesteps: int,
    role: str,
    image_size: tuple[int, int] | None = None,
    frame_base: int = 0,
) -> tuple[int, int] | None:
    """Check one sequence (``role`` is "ground truth" or "results"); return its image size.

    Checks: frames in ``0..num_timesteps-1``; unique ids per frame; RLE strings that decode to
    ``height * width`` pixels; one image size, equal to ``image_size`` when given (the ground
    truth's); disjoint masks per frame (ignore regions included).
    """
    where = _where(seq, role)
    objects = [o for objs in seq.frames.values() for o in objs]
    if not objects:
        return image_size
    for frame, objs in seq.frames.items():
        if not 0 <= frame < num_timesteps and objs:
            raise MotsFormatError(
                where,
                _line_of(seq, frame, objs[0].obj_id, frame_base),
                f"{role}: frame {frame + frame_base} is beyond the sequence's "
                f"{num_timesteps} frames ({frame_base}..{num_timesteps - 1 + frame_base})",
            )
        if len(objs) > 1:
            ids = [o.obj_id for o in objs]
            if len(set(ids)) != len(ids):
                dup = sorted({i for i in ids if ids.count(i) > 1})
                raise MotsFormatError(
                    where,
                    _line_of(seq, frame, dup[0], frame_base),
                    f"{role}: frame {frame + frame_base}: object id(s) {', '.join(map(str, dup))} appear more than once",
                )
    totals, problems = rle_totals([o.rle for o in objects])
    sizes = np.array([(o.height, o.width) for o in objects], dtype=np.int64)
    expected = image_size if image_size is not None else (int(sizes[0, 0]), int(sizes[0, 1]))
    wrong_size = np.flatnonzero((sizes[:, 0] != expected[0]) | (sizes[:, 1] != expected[1]))
    if wrong_size.size:
        o = objects[int(wrong_size[0])]
        raise MotsFormatError(
            where,
            _line_of(seq, o.frame, o.obj_id, frame_base),
            f"{role}: frame {o.frame + frame_base} object {o.obj_id}: image size {o.height}x{o.width}, "
            f"expected {expected[0]}x{expected[1]} (the ground truth's and the rest of the sequence's)",
        )
    bad = [i for i, p in enumerate(problems) if p is not None]
    bad_total = np.flatnonzero(totals != sizes[:, 0] * sizes[:, 1])
    if bad or bad_total.size:
        i = bad[0] if bad else int(bad_total[0])
        o = objects[i]
        reason = problems[i] or f"RLE covers {int(totals[i])} pixels, expected {o.height}x{o.width} = {o.height * o.width}"
        raise MotsFormatError(where, _line_of(seq, o.frame, o.obj_id, frame_base), f"{role}: frame {o.frame + frame_base} object {o.obj_id}: {reason}")
    # Disjoint masks: the union's area equals the sum of areas (one pycocotools merge per frame);
    # only a frame that fails this goes through the pairwise search for the message.
    for frame, objs in seq.frames.items():
        if len(objs) < 2:
            continue
        rles = [o.rle_dict for o in objs]
        union = mask_utils.area(mask_utils.merge(rles, intersect=False))
        if int(union) == int(np.sum(mask_utils.area(rles), dtype=np.int64)):
            continue
        pairs = find_overlaps(objs)
        if pairs:
            a, b = pairs[0]
            listed = "; ".join(f"{x} and {y}" for x, y in pairs[:5])
            raise MotsFormatError(
                where,
                _line_of(seq, frame, b, frame_base),
                f"{role}: frame {frame + frame_base}: masks of objects {listed} overlap; masks in a frame must be disjoint",
            )
    return expected
