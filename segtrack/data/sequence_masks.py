"""The masks of a sequence as columns: frame, id, class and size per object, and decoded intervals.

:func:`segtrack.data.validation.validate_sequence` checks and returns a :class:`SequenceMasks`;
the evaluator matches masks on its sorted foreground intervals instead of decoding again.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from segtrack.data.mots_objects import MotsObject, MotsSequence
from segtrack.data.rle_counts import RleDecoding, decode_rle_counts


@dataclass
class SequenceMasks:
    """Columnar view of a sequence's objects: frame order, file order within a frame.

    ``frame``, ``obj_id``, ``class_id``, ``height``, ``width`` are ``int64 [N]`` (0-based frames);
    ``objects[i]`` is object ``i``; ``rle`` holds the decoded strings (with intervals). Built by
    :meth:`from_sequence`; :func:`validate_sequence` checks and returns it, and the evaluator
    reads the intervals from it instead of decoding again.
    """

    objects: list[MotsObject]
    frame: np.ndarray
    obj_id: np.ndarray
    class_id: np.ndarray
    height: np.ndarray
    width: np.ndarray
    rle: RleDecoding
    # Computed on first use (the overlap check, then matching, read the same arrays).
    _sorted: tuple[np.ndarray, np.ndarray, np.ndarray] | None = field(default=None, init=False, repr=False)
    _areas: np.ndarray | None = field(default=None, init=False, repr=False)

    @classmethod
    def from_sequence(cls, seq: MotsSequence) -> "SequenceMasks":
        objects = list(seq.objects())
        n = len(objects)

        def column(name: str) -> np.ndarray:
            return np.fromiter((getattr(o, name) for o in objects), dtype=np.int64, count=n)

        return cls(
            objects=objects,
            frame=column("frame"),
            obj_id=column("obj_id"),
            class_id=column("class_id"),
            height=column("height"),
            width=column("width"),
            rle=decode_rle_counts([o.rle for o in objects]),
        )

    def __len__(self) -> int:
        return len(self.objects)

    @property
    def image_size(self) -> tuple[int, int] | None:
        """``(height, width)`` of the first object, or ``None`` for an empty sequence."""
        if not self.objects:
            return None
        return int(self.height[0]), int(self.width[0])

    def areas(self) -> np.ndarray:
        """``int64 [N]`` mask areas in pixels."""
        if self._areas is None:
            self._areas = self.rle.areas()
        return self._areas

    def sorted_intervals(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Foreground intervals of all objects on one axis, sorted: ``(start, end, owner)``.

        A pixel of frame ``f`` at column-major index ``p`` sits at ``f * H * W + p``, so
        intervals of different frames never meet. Needs one image size (checked by
        :func:`validate_sequence`). ``int64 [K]`` each; ``owner`` indexes :attr:`objects`.
        """
        if self._sorted is None:
            r = self.rle
            if r.fg_owner.size == 0:
                empty = np.zeros(0, dtype=np.int64)
                self._sorted = (empty, empty.copy(), empty.copy())
            else:
                pixels = self.height[0] * self.width[0]
                offset = self.frame[r.fg_owner] * pixels
                start = r.fg_start + offset
                # Each object's intervals are sorted and objects come frame by frame, so the
                # array is a few sorted runs per frame: a stable (merge) sort is near linear.
                order = np.argsort(start, kind="stable")
                self._sorted = (start[order], (r.fg_end + offset)[order], r.fg_owner[order])
        return self._sorted
