"""Per-frame detections as the tracker consumes them (NumPy only).

``FrameDetections`` is the single input type of :meth:`segtrack.tracking.Tracker.update`. It is
built either directly from arrays or from one frame of the network's eval output
(:meth:`FrameDetections.from_network`). Masks are held as box crops
(:class:`~segtrack.tracking.masks.MaskCrop`), so the tracker's work follows the objects' size,
not the frame's; give crops directly where the masks come as crops (RLE, a paste into the box).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from segtrack.tracking.masks import MaskCrop, crops_from_masks, stack_masks


def _as_array(value: object, name: str) -> np.ndarray:
    # Tensors (CPU) expose __array__, so np.asarray also accepts them without importing torch.
    try:
        return np.asarray(value)
    except Exception as err:  # pragma: no cover - defensive: exotic inputs
        raise TypeError(f"FrameDetections: {name} cannot be converted to a NumPy array: {err}") from None


class FrameDetections:
    """Detections of one frame.

    Arrays (N detections, image ``H x W``, embedding size ``D``):

    - ``boxes``: ``float32 [N, 4]`` as ``x1, y1, x2, y2`` in pixels.
    - ``labels``: ``int64 [N]`` class ids (1 car, 2 pedestrian; other labels are not tracked).
    - ``scores``: ``float32 [N]`` in ``[0, 1]``.
    - ``masks``: binary masks, given either as ``bool [N, H, W]`` frame arrays or as N
      :class:`~segtrack.tracking.masks.MaskCrop` of one frame size (then ``size = (H, W)`` is
      needed when N = 0). They are held as crops (:attr:`crops`); the :attr:`masks` property
      builds the ``[N, H, W]`` array on first use for code that wants frame arrays.
    - ``embeddings``: ``float32 [N, D]`` association vectors (compared by Euclidean distance).

    The constructor converts dtypes and checks shapes; a mismatch raises ``ValueError`` naming
    the field and the expected shape. ``N = 0`` is allowed (``masks`` then keeps ``H, W``).
    """

    def __init__(
        self,
        boxes: object,
        labels: object,
        scores: object,
        masks: object,
        embeddings: object,
        size: tuple[int, int] | None = None,
    ) -> None:
        boxes = _as_array(boxes, "boxes").astype(np.float32, copy=False)
        labels = _as_array(labels, "labels")
        scores = _as_array(scores, "scores").astype(np.float32, copy=False)
        embeddings = _as_array(embeddings, "embeddings").astype(np.float32, copy=False)
        full: np.ndarray | None = None
        if isinstance(masks, (list, tuple)) and all(isinstance(m, MaskCrop) for m in masks):
            crops = list(masks)
            if not crops and size is None:
                raise ValueError("FrameDetections: an empty list of mask crops needs size=(H, W)")
            sizes = {m.size for m in crops}
            if size is not None:
                sizes.add((int(size[0]), int(size[1])))
            if len(sizes) != 1:
                raise ValueError(f"FrameDetections: mask crops must share one frame size (and match size=), got {sorted(sizes)}")
            height, width = sizes.pop()
        else:
            full = _as_array(masks, "masks")
            if full.ndim != 3:
                raise ValueError(f"FrameDetections: masks must be [N, H, W] or a list of MaskCrop, got shape {tuple(full.shape)}")
            full = full.astype(bool, copy=False)
            height, width = int(full.shape[1]), int(full.shape[2])
            crops = crops_from_masks(full)
        n = len(crops)
        if boxes.shape != (n, 4):
            raise ValueError(f"FrameDetections: boxes must be [N, 4] = [{n}, 4], got shape {tuple(boxes.shape)}")
        if labels.shape != (n,):
            raise ValueError(f"FrameDetections: labels must be [N] = [{n}], got shape {tuple(labels.shape)}")
        if scores.shape != (n,):
            raise ValueError(f"FrameDetections: scores must be [N] = [{n}], got shape {tuple(scores.shape)}")
        if embeddings.ndim != 2 or embeddings.shape[0] != n:
            raise ValueError(f"FrameDetections: embeddings must be [N, D] with N = {n}, got shape {tuple(embeddings.shape)}")
        if labels.size and not np.issubdtype(labels.dtype, np.integer):
            if not np.all(np.equal(np.mod(labels, 1), 0)):
                raise ValueError(f"FrameDetections: labels must be integer class ids, got {labels.dtype} values {labels[:5].tolist()}")
        if n and (not np.all(np.isfinite(scores)) or scores.min() < 0.0 or scores.max() > 1.0):
            raise ValueError(f"FrameDetections: scores must lie in [0, 1], got range [{scores.min()}, {scores.max()}]")
        if n and not np.all(np.isfinite(embeddings)):
            raise ValueError("FrameDetections: embeddings contain NaN or infinite values")
        if n and not np.all(np.isfinite(boxes)):
            raise ValueError("FrameDetections: boxes contain NaN or infinite values")
        self.boxes = boxes
        self.labels = labels.astype(np.int64, copy=False)
        self.scores = scores
        self.crops = crops
        self.embeddings = embeddings
        self._size = (height, width)
        self._masks = full

    @classmethod
    def _subset(cls, parent: "FrameDetections", index: np.ndarray) -> "FrameDetections":
        # A subset of checked detections needs no second check (the tracker selects per class).
        out = cls.__new__(cls)
        out.boxes = parent.boxes[index]
        out.labels = parent.labels[index]
        out.scores = parent.scores[index]
        out.crops = [parent.crops[i] for i in index.tolist()]
        out.embeddings = parent.embeddings[index]
        out._size = parent._size
        out._masks = None
        return out

    @property
    def masks(self) -> np.ndarray:
        """``bool [N, H, W]`` frame arrays of the masks (built from the crops on first use)."""
        if self._masks is None:
            self._masks = stack_masks(self.crops, *self._size)
        return self._masks

    def __len__(self) -> int:
        return len(self.crops)

    def __repr__(self) -> str:
        return f"FrameDetections(n={len(self)}, size={self._size}, labels={self.labels.tolist()})"

    @property
    def height(self) -> int:
        return self._size[0]

    @property
    def width(self) -> int:
        return self._size[1]

    @property
    def embedding_dim(self) -> int:
        return int(self.embeddings.shape[1])

    def mask_areas(self) -> np.ndarray:
        """``int64 [N]`` pixel count of each mask."""
        return np.array([m.area for m in self.crops], dtype=np.int64).reshape(len(self))

    def select(self, index: np.ndarray) -> "FrameDetections":
        """The detections at ``index`` (integer indices or a boolean ``[N]`` mask), in that order."""
        index = np.asarray(index)
        if index.dtype == bool:
            if index.shape != (len(self),):
                raise ValueError(f"FrameDetections.select: a boolean index must be [N] = [{len(self)}], got shape {tuple(index.shape)}")
            return FrameDetections._subset(self, np.flatnonzero(index))  # in range by construction
        index = index.astype(np.int64, copy=False).reshape(-1)
        if index.size and (index.min() < -len(self) or index.max() >= len(self)):
            raise IndexError(f"FrameDetections.select: index out of range for {len(self)} detections: {index.tolist()}")
        return FrameDetections._subset(self, index)

    @classmethod
    def empty(cls, height: int, width: int, dim: int) -> "FrameDetections":
        """No detections in an ``height x width`` frame with ``dim``-d embeddings."""
        if height <= 0 or width <= 0 or dim <= 0:
            raise ValueError(f"FrameDetections.empty: height, width and dim must be positive, got {height}, {width}, {dim}")
        return cls(
            boxes=np.zeros((0, 4), np.float32),
            labels=np.zeros((0,), np.int64),
            scores=np.zeros((0,), np.float32),
            masks=np.zeros((0, height, width), bool),
            embeddings=np.zeros((0, dim), np.float32),
        )

    @classmethod
    def from_network(cls, det: Mapping[str, object], mask_threshold: float = 0.5) -> "FrameDetections":
        """Build from one frame of ``SegTrackNet`` eval output, converted to NumPy.

        ``det`` holds ``boxes [N, 4]``, ``labels [N]``, ``scores [N]``, ``masks`` as
        probabilities ``[N, 1, H, W]`` or ``[N, H, W]`` (or already boolean), and
        ``embeddings [N, D]``. Probability masks are binarised with ``mask > mask_threshold``.
        """
        missing = [k for k in ("boxes", "labels", "scores", "masks", "embeddings") if k not in det]
        if missing:
            raise ValueError(f"FrameDetections.from_network: detection dict lacks {missing}; got keys {sorted(det)}")
        if not 0.0 <= mask_threshold < 1.0:
            raise ValueError(f"FrameDetections.from_network: mask_threshold must be in [0, 1), got {mask_threshold}")
        masks = _as_array(det["masks"], "masks")
        if masks.ndim == 4:
            if masks.shape[1] != 1:
                raise ValueError(f"FrameDetections.from_network: masks must be [N, 1, H, W] or [N, H, W], got shape {tuple(masks.shape)}")
            masks = masks[:, 0]
        if masks.dtype != bool:
            masks = masks > mask_threshold
        return cls(
            boxes=_as_array(det["boxes"], "boxes"),
            labels=_as_array(det["labels"], "labels"),
            scores=_as_array(det["scores"], "scores"),
            masks=masks,
            embeddings=_as_array(det["embeddings"], "embeddings"),
        )
