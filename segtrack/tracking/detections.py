"""Per-frame detections as the tracker consumes them (NumPy only).

``FrameDetections`` is the single input type of :meth:`segtrack.tracking.Tracker.update`. It is
built either directly from arrays or from one frame of the network's eval output
(:meth:`FrameDetections.from_network`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np


def _as_array(value: object, name: str) -> np.ndarray:
    # Tensors (CPU) expose __array__, so np.asarray also accepts them without importing torch.
    try:
        return np.asarray(value)
    except Exception as err:  # pragma: no cover - defensive: exotic inputs
        raise TypeError(f"FrameDetections: {name} cannot be converted to a NumPy array: {err}") from None


@dataclass
class FrameDetections:
    """Detections of one frame.

    Arrays (N detections, image ``H x W``, embedding size ``D``):

    - ``boxes``: ``float32 [N, 4]`` as ``x1, y1, x2, y2`` in pixels.
    - ``labels``: ``int64 [N]`` class ids (1 car, 2 pedestrian; other labels are not tracked).
    - ``scores``: ``float32 [N]`` in ``[0, 1]``.
    - ``masks``: ``bool [N, H, W]`` binary masks at the image size.
    - ``embeddings``: ``float32 [N, D]`` association vectors (compared by Euclidean distance).

    The constructor converts dtypes and checks shapes; a mismatch raises ``ValueError`` naming
    the field and the expected shape. ``N = 0`` is allowed (``masks`` then keeps ``H, W``).
    """

    boxes: np.ndarray
    labels: np.ndarray
    scores: np.ndarray
    masks: np.ndarray
    embeddings: np.ndarray

    def __post_init__(self) -> None:
        boxes = _as_array(self.boxes, "boxes").astype(np.float32, copy=False)
        labels = _as_array(self.labels, "labels")
        scores = _as_array(self.scores, "scores").astype(np.float32, copy=False)
        masks = _as_array(self.masks, "masks")
        embeddings = _as_array(self.embeddings, "embeddings").astype(np.float32, copy=False)
        if masks.ndim != 3:
            raise ValueError(f"FrameDetections: masks must be [N, H, W], got shape {tuple(masks.shape)}")
        n = masks.shape[0]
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
        self.masks = masks.astype(bool, copy=False)
        self.embeddings = embeddings

    def __len__(self) -> int:
        return int(self.masks.shape[0])

    @property
    def height(self) -> int:
        return int(self.masks.shape[1])

    @property
    def width(self) -> int:
        return int(self.masks.shape[2])

    @property
    def embedding_dim(self) -> int:
        return int(self.embeddings.shape[1])

    def mask_areas(self) -> np.ndarray:
        """``int64 [N]`` pixel count of each mask."""
        # Row by row: np.count_nonzero without an axis is the fast popcount path (3x the axis form).
        return np.array([np.count_nonzero(m) for m in self.masks], dtype=np.int64).reshape(len(self))

    def select(self, index: np.ndarray) -> "FrameDetections":
        """The detections at ``index`` (integer indices or a boolean ``[N]`` mask), in that order."""
        index = np.asarray(index)
        return FrameDetections(
            boxes=self.boxes[index],
            labels=self.labels[index],
            scores=self.scores[index],
            masks=self.masks[index],
            embeddings=self.embeddings[index],
        )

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
