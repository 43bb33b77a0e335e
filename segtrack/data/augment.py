"""Window augmentation: one draw per window, applied identically to every frame of it.

Track R-CNN shares the flip across a window so that motion stays consistent; segtrack shares every
parameter (flip, scale, brightness, gamma). Geometry and photometry are applied to ``uint8``
NumPy arrays with OpenCV before the window becomes tensors, so a full KITTI window stays cheap:
images are resized with area (down) / linear (up) interpolation, masks with nearest neighbour,
and brightness and gamma are one 256-entry lookup table that also converts to float ``[0, 1]``.
Boxes are never transformed directly: the dataset recomputes them from the transformed masks
(:func:`boxes_from_masks`), so a flipped mask's box is exactly the flipped box.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import torch.utils.data

# cv2.resize handles at most this many channels at once (CV_CN_MAX).
_CV_MAX_CHANNELS = 512


@dataclass(frozen=True)
class AugmentParams:
    """The parameters drawn for one window.

    ``scale`` multiplies both image sides; ``brightness`` multiplies intensities (1 = none);
    ``gamma`` is the exponent applied after brightness (``out = clip(x * brightness, 0, 1) ** gamma``).
    """

    hflip: bool = False
    scale: float = 1.0
    brightness: float = 1.0
    gamma: float = 1.0

    @property
    def is_photometric_identity(self) -> bool:
        return self.brightness == 1.0 and self.gamma == 1.0


IDENTITY = AugmentParams()


class WindowAugment:
    """Draws :class:`AugmentParams` for a window.

    - ``hflip_prob``: probability of a horizontal flip.
    - ``scale_range``: ``(lo, hi)``; the scale is drawn log-uniformly, so shrinking and growing by
      the same factor are equally likely. ``(1, 1)`` disables it.
    - ``brightness``: factor drawn uniformly from ``[1 - b, 1 + b]``.
    - ``gamma``: exponent drawn log-uniformly from ``[1 - g, 1 + g]`` (``g < 1``).
    - ``seed`` / ``generator``: reproducible draws. In DataLoader workers the stream is derived
      from ``(seed, worker id)`` so workers do not repeat each other; with neither given, from
      torch's per-worker seed, which changes every epoch.
    """

    def __init__(
        self,
        hflip_prob: float = 0.5,
        scale_range: tuple[float, float] = (0.8, 1.2),
        brightness: float = 0.2,
        gamma: float = 0.2,
        seed: int | None = None,
        generator: np.random.Generator | None = None,
    ) -> None:
        if not 0.0 <= hflip_prob <= 1.0:
            raise ValueError(f"hflip_prob must be in [0, 1], got {hflip_prob}")
        lo, hi = (float(v) for v in scale_range)
        if not 0.0 < lo <= hi:
            raise ValueError(f"scale_range must be (lo, hi) with 0 < lo <= hi, got {scale_range}")
        if not 0.0 <= brightness < 1.0:
            raise ValueError(f"brightness must be in [0, 1), got {brightness}")
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma must be in [0, 1), got {gamma}")
        if seed is not None and generator is not None:
            raise ValueError("pass seed or generator, not both")
        if seed is not None and seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed}")
        self.hflip_prob = float(hflip_prob)
        self.scale_range = (lo, hi)
        self.brightness = float(brightness)
        self.gamma = float(gamma)
        self.seed = seed
        self._generator = generator
        self._generator_key: tuple[int, ...] | None = None

    def _rng(self) -> np.random.Generator:
        if self._generator is not None and self._generator_key is None:
            return self._generator  # the caller's own stream
        key = _worker_key(self.seed)
        if self._generator is None or key != self._generator_key:
            self._generator = np.random.default_rng(list(key))
            self._generator_key = key
        return self._generator

    def sample(self) -> AugmentParams:
        """Draw the parameters of one window."""
        rng = self._rng()
        hflip = bool(rng.random() < self.hflip_prob)
        lo, hi = self.scale_range
        scale = float(math.exp(rng.uniform(math.log(lo), math.log(hi)))) if hi > lo else lo
        b = float(rng.uniform(1.0 - self.brightness, 1.0 + self.brightness)) if self.brightness else 1.0
        if self.gamma:
            g = float(math.exp(rng.uniform(math.log(1.0 - self.gamma), math.log(1.0 + self.gamma))))
        else:
            g = 1.0
        return AugmentParams(hflip=hflip, scale=scale, brightness=b, gamma=g)

    def __repr__(self) -> str:
        return (
            f"WindowAugment(hflip_prob={self.hflip_prob}, scale_range={self.scale_range}, "
            f"brightness={self.brightness}, gamma={self.gamma}, seed={self.seed})"
        )


def _worker_key(seed: int | None) -> tuple[int, ...]:
    """Identifies the random stream of this process: ``(seed, worker id)`` or torch's worker seed."""
    worker = torch.utils.data.get_worker_info()
    if seed is not None:
        # SeedSequence entropy must be non-negative: worker ids shift by one, 0 = main process.
        return (seed, 0 if worker is None else worker.id + 1)
    if worker is not None:
        return (worker.seed,)
    return (torch.initial_seed(),)


def scaled_size(height: int, width: int, scale: float) -> tuple[int, int]:
    """``(H', W')`` after scaling, rounded, at least 1 pixel."""
    return max(1, int(round(height * scale))), max(1, int(round(width * scale)))


def resize_image(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize a ``uint8 [H, W, 3]`` image to ``size = (H', W')``."""
    h, w = image.shape[:2]
    if (h, w) == size:
        return image
    # Area averaging avoids aliasing when shrinking; linear is the usual choice when growing.
    interp = cv2.INTER_AREA if size[0] * size[1] < h * w else cv2.INTER_LINEAR
    return cv2.resize(image, (size[1], size[0]), interpolation=interp)


def resize_masks(masks: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize ``uint8 [H, W, N]`` masks to ``[H', W', N]`` with nearest neighbour (pixel centres)."""
    h, w = masks.shape[:2]
    n = masks.shape[2]
    if (h, w) == size:
        return masks
    if n == 0:
        return np.zeros((size[0], size[1], 0), dtype=np.uint8)
    out = np.empty((size[0], size[1], n), dtype=np.uint8)
    for start in range(0, n, _CV_MAX_CHANNELS):
        chunk = np.ascontiguousarray(masks[:, :, start : start + _CV_MAX_CHANNELS])
        resized = cv2.resize(chunk, (size[1], size[0]), interpolation=cv2.INTER_NEAREST_EXACT)
        out[:, :, start : start + _CV_MAX_CHANNELS] = resized.reshape(size[0], size[1], -1)
    return out


def photometric_lut(params: AugmentParams) -> np.ndarray:
    """``float32[256]``: uint8 intensity -> augmented float in ``[0, 1]``."""
    x = np.arange(256, dtype=np.float64) / 255.0
    x = np.clip(x * params.brightness, 0.0, 1.0) ** params.gamma
    return x.astype(np.float32)


def augment_frame(
    image: np.ndarray, masks: np.ndarray, params: AugmentParams, size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """Geometry of one frame: resize to ``size`` then flip (if ``params.hflip``).

    ``image`` is ``uint8 [H, W, 3]``, ``masks`` ``uint8 [H, W, N]`` (ignore mask included as
    one of the channels by the caller). Returns arrays of the new size; photometry is separate
    (:func:`photometric_lut`) because it applies to the image only.
    """
    image = resize_image(image, size)
    masks = resize_masks(masks, size)
    if params.hflip:
        image = image[:, ::-1]
        masks = masks[:, ::-1]
    return image, masks


def boxes_from_masks(masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tight boxes of ``[N, H, W]`` masks.

    Returns ``(boxes float32[N, 4], nonempty bool[N])``. Boxes are ``x1, y1, x2, y2`` in pixel
    edge coordinates (a mask covering columns 3..7 gives ``x1 = 3, x2 = 8``, the COCO
    ``x + w`` convention), so under a horizontal flip of width ``W`` a box maps to
    ``(W - x2, y1, W - x1, y2)`` exactly. Empty masks get a zero box and ``nonempty = False``.
    """
    n, h, w = masks.shape
    boxes = np.zeros((n, 4), dtype=np.float32)
    if n == 0:
        return boxes, np.zeros(0, dtype=bool)
    cols = masks.any(axis=1)  # [N, W]
    rows = masks.any(axis=2)  # [N, H]
    nonempty = cols.any(axis=1)
    boxes[:, 0] = cols.argmax(axis=1)
    boxes[:, 2] = w - cols[:, ::-1].argmax(axis=1)
    boxes[:, 1] = rows.argmax(axis=1)
    boxes[:, 3] = h - rows[:, ::-1].argmax(axis=1)
    boxes[~nonempty] = 0.0
    return boxes, nonempty
