"""What the distance estimators read from a frame's masks: extent, ground contact, occlusion flags.

Rows and columns are pixel indices; the top of the mask is the upper edge of its top row
(``top - 0.5`` in pixel-centre coordinates), the ground contact the lower edge of its bottom row
(``bottom + 0.5``).

Occlusion between masks of one frame: on a flat road the object whose mask reaches lower in the
image is the nearer one. A mask's bottom is *occluded* when, in at least ``OCCLUDED_FRACTION``
of its columns, the pixels just below its lowest pixel belong to a nearer mask; its top is
occluded likewise from above. An occluded bottom hides the ground contact, an occluded top cuts
the height.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Fraction of a mask's columns that must border a nearer mask for that side to count as hidden.
OCCLUDED_FRACTION = 0.25
#: How far (pixels) beyond a mask's edge a nearer mask still counts as touching it.
TOUCH_PIXELS = 2


@dataclass(frozen=True)
class MaskMeasurement:
    """Image measurements of one object mask (pixel units; see the module docstring)."""

    top: int
    bottom: int
    left: int
    right: int
    area: int
    touches_top: bool
    touches_bottom: bool
    touches_side: bool
    top_occluded: bool = False
    bottom_occluded: bool = False

    @property
    def v_top(self) -> float:
        return self.top - 0.5

    @property
    def v_bottom(self) -> float:
        return self.bottom + 0.5

    @property
    def u_center(self) -> float:
        return 0.5 * (self.left + self.right)

    @property
    def height_px(self) -> float:
        return float(self.bottom - self.top + 1)


def measure_masks(masks: np.ndarray) -> list[MaskMeasurement]:
    """One :class:`MaskMeasurement` per mask of ``masks`` (``[N, H, W]``, disjoint, non-empty).

    The masks of one frame are measured together, since occlusion flags depend on the others.
    """
    masks = np.asarray(masks, dtype=bool)
    if masks.ndim != 3:
        raise ValueError(f"masks: expected [N, H, W], got shape {tuple(masks.shape)}")
    n, height, width = masks.shape
    owner = np.full((height, width), -1, dtype=np.int64)
    extents = []
    for i in range(n):
        rows = np.flatnonzero(masks[i].any(axis=1))
        cols = np.flatnonzero(masks[i].any(axis=0))
        if rows.size == 0:
            raise ValueError(f"masks[{i}]: empty mask; expected at least one pixel")
        extents.append((int(rows[0]), int(rows[-1]), int(cols[0]), int(cols[-1])))
        owner[masks[i]] = i
    bottoms = np.array([e[1] for e in extents])
    out: list[MaskMeasurement] = []
    for i, (top, bottom, left, right) in enumerate(extents):
        crop = masks[i, top : bottom + 1, left : right + 1]
        present = crop.any(axis=0)
        col_idx = np.flatnonzero(present)
        first = top + np.argmax(crop[:, present], axis=0)
        last = top + crop.shape[0] - 1 - np.argmax(crop[::-1, present], axis=0)
        cols = left + col_idx
        below = _nearer_neighbour(owner, bottoms, i, last, cols, +1, height)
        above = _nearer_neighbour(owner, bottoms, i, first, cols, -1, height)
        out.append(
            MaskMeasurement(
                top=top,
                bottom=bottom,
                left=left,
                right=right,
                area=int(masks[i].sum()),
                touches_top=top <= 0,
                touches_bottom=bottom >= height - 1,
                touches_side=left <= 0 or right >= width - 1,
                top_occluded=bool(above.mean() >= OCCLUDED_FRACTION),
                bottom_occluded=bool(below.mean() >= OCCLUDED_FRACTION),
            )
        )
    return out


def _nearer_neighbour(
    owner: np.ndarray, bottoms: np.ndarray, i: int, edge_rows: np.ndarray, cols: np.ndarray, step: int, height: int
) -> np.ndarray:
    """``bool [C]``: per column, a mask reaching lower than mask ``i`` lies within
    ``TOUCH_PIXELS`` beyond ``edge_rows`` in direction ``step``."""
    hit = np.zeros(cols.size, dtype=bool)
    for k in range(1, TOUCH_PIXELS + 1):
        rows = edge_rows + step * k
        inside = (rows >= 0) & (rows < height)
        who = np.full(cols.size, -1, dtype=np.int64)
        who[inside] = owner[rows[inside], cols[inside]]
        other = (who >= 0) & (who != i)
        hit[other] |= bottoms[who[other]] > bottoms[i]
    return hit
