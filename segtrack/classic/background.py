"""Stage 1: adaptive background model -> foreground mask.

OpenCV's ``BackgroundSubtractorMOG2`` (Zivkovic's adaptive mixture of Gaussians, the
Stauffer-Grimson model that "Combining Multiple Tracking Modalities for Vehicle Tracking in
Traffic Intersections" uses with six Gaussians per pixel) with an explicit
learning rate and shadow detection (shadow pixels are dropped). Around it:

- Start: the per-pixel median of the first ``bootstrap_frames`` frames seeds the model
  (learning rate 1 on the median image), and the pixel noise measured on those frames (the
  median absolute deviation from the median) is the initial variance, so the model is
  sharp from the first frame even when objects move through every frame of a short clip.
- Global illumination: each frame is mapped back through its per-channel gain and offset
  against the reference image (a robust line fit over a grid of pixels, see :meth:`_gain`),
  so drift, exposure control and a sudden global light change never reach the mixture at
  all (0 frames to adapt). Where the fit is worse than in the bootstrap frames (its median
  residual larger), the foreground test is widened by the square of the ratio (at most 16x).
- A frame that is still more than ``realign_fraction`` foreground, and twice the previous
  frame's, is tested for camera shake:
  the reference image, translated by the frame's phase-correlation shift against it, restarts
  the model if it halves the frame's foreground (0 frames to adapt). A frame still more than
  ``reset_fraction`` foreground after that (a light change that is not global), the model restarts
  from the frame itself: that frame yields no foreground and the next one is compared against
  it (1 frame to adapt; objects standing in that frame belong to the background until they
  move off).
- Frames wider than ``max_width`` are modelled at a reduced size (INTER_AREA); the blob stage
  brings regions back to the source size.
"""

from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np

from segtrack.classic.config import BackgroundConfig

#: Smallest initial variance handed to MOG2 (its own ``varMin`` default).
_MIN_VARIANCE = 4.0


class BackgroundModel:
    """Foreground masks for the frames of one fixed camera, in order.

    ``frame_size`` is the source ``(H, W)``; frames are RGB ``uint8 [H, W, 3]``.
    ``model_size`` is the ``(h, w)`` the mixture runs at; :meth:`apply` returns ``bool [h, w]``.
    """

    def __init__(self, cfg: BackgroundConfig, frame_size: tuple[int, int]) -> None:
        self.cfg = cfg
        height, width = frame_size
        self.scale = min(1.0, cfg.max_width / float(width))
        self.model_size = (max(1, round(height * self.scale)), max(1, round(width * self.scale)))
        self.frame_size = (height, width)
        self.variance = 15.0  # OpenCV's initial variance until bootstrap measures the noise
        self.reference: np.ndarray | None = None  # float32 [h, w, 3], what gains are measured against
        self.resets = 0  # restarts from a frame (no foreground in that frame)
        self.realignments = 0  # restarts from the reference shifted onto a moved camera
        self.last_gain = np.array([[1.0] * 3, [0.0] * 3], np.float32)  # (gain, offset) per channel
        self.last_fraction = 0.0
        self._previous_fraction = 0.0
        # Median residual of the light fit: in the bootstrap frames, and in the last frame.
        self.base_spread = 1.0
        self.last_spread = 1.0
        self._mog: cv2.BackgroundSubtractorMOG2 | None = None
        h, w = self.model_size
        # A fixed grid of pixels (about 2,000) for the gain estimate.
        step = max(1, int(np.sqrt(h * w / 2000.0)))
        self._grid = (slice(step // 2, None, step), slice(step // 2, None, step))

    def resize(self, frame: np.ndarray) -> np.ndarray:
        """``frame`` at the model size (a view of it when no scaling is needed)."""
        if frame.shape[:2] != self.frame_size:
            raise ValueError(f"background model: frame of size {frame.shape[:2]}, the sequence's is {self.frame_size}")
        if self.scale == 1.0:
            return frame
        h, w = self.model_size
        return cv2.resize(frame, (w, h), interpolation=cv2.INTER_AREA)

    def bootstrap(self, frames: Sequence[np.ndarray]) -> None:
        """Seed the model with the per-pixel median of ``frames`` (source-size RGB) and their noise."""
        small = [self.resize(f) for f in frames]
        if not small:
            return
        stack = np.stack(small).astype(np.float32)
        median = np.median(stack, axis=0)
        if len(small) >= 3:
            # Per-frame gains first, or illumination drift over the clip would count as noise.
            spreads = []
            for k in range(len(small)):
                gain = self._gain(stack[k], median)
                stack[k] = (stack[k] - gain[1]) / gain[0]
                spreads.append(self.last_spread)
            self.base_spread = max(0.5, float(np.median(spreads)))
            # A grid of pixels is plenty for one noise level, and the median of all is slow.
            mad = float(np.median(np.abs(stack[:, ::3, ::3] - median[None, ::3, ::3])))
            self.variance = max(_MIN_VARIANCE, (1.4826 * mad) ** 2)
            for _ in range(2):
                median = self._refine(stack, median)
        self._restart(median)

    def _refine(self, stack: np.ndarray, median: np.ndarray) -> np.ndarray:
        """Median again, without the pixels of each frame that lie inside a filled foreground region.

        An object that covers a pixel in most of the clip pulls the plain median to its colour; its
        region (holes filled) still stands out in the frames where it differs, so leaving those
        regions out lets the background show through. Pixels left out of every frame keep the
        plain median.
        """
        threshold = self.cfg.var_threshold * self.variance
        keep = np.empty(stack.shape[:3], bool)
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))
        for k in range(stack.shape[0]):
            d2 = ((stack[k] - median) ** 2).sum(axis=2)
            fg = (d2 > threshold).astype(np.uint8)
            fg = cv2.morphologyEx(fg, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
            fg = cv2.morphologyEx(fg, cv2.MORPH_CLOSE, kernel)
            fg = cv2.dilate(fg, kernel)
            keep[k] = fg == 0
        seen = keep.any(axis=0)
        refined = median.copy()
        if seen.any():
            # The median of each pixel's kept values: NaN sorts last, so the kept ones lead.
            values = np.sort(np.where(keep[..., None], stack, np.nan)[:, seen], axis=0)
            count = keep[:, seen].sum(axis=0)[:, None].repeat(3, axis=1)
            low = np.take_along_axis(values, ((count - 1) // 2)[None], axis=0)[0]
            high = np.take_along_axis(values, (count // 2)[None], axis=0)[0]
            refined[seen] = 0.5 * (low + high)
        never = ~seen
        if never.any() and seen.any():
            # Background no frame showed (an object over it all along): filled in from around it.
            refined = cv2.inpaint(np.clip(refined, 0, 255).astype(np.uint8), never.astype(np.uint8), 5, cv2.INPAINT_TELEA)
            refined = refined.astype(np.float32)
        return refined

    def apply(self, frame: np.ndarray) -> np.ndarray:
        """Foreground ``bool [h, w]`` (model size) of the next frame; shadows are background."""
        small = self.resize(frame)
        if self._mog is None:
            self._restart(small.astype(np.float32))
            self.last_fraction = 0.0
            return np.zeros(self.model_size, bool)
        image = small
        if self.cfg.gain_compensation and self.reference is not None:
            gain = self._gain(small, self.reference)
            self.last_gain = gain
            if np.any(np.abs(gain[0] - 1.0) > 1e-3) or np.any(np.abs(gain[1]) > 0.5):
                # One 256-entry table per channel: far cheaper than float arithmetic on the frame.
                levels = np.arange(256, dtype=np.float32)[:, None]
                table = np.clip(np.rint((levels - gain[1][None, :]) / gain[0][None, :]), 0, 255).astype(np.uint8)
                image = cv2.LUT(small, table.reshape(256, 1, 3))
            # A fit worse than in the bootstrap frames (an exposure change the line only
            # approximates) leaves residuals all over the frame: widen the test by as much.
            widen = min(16.0, max(1.0, (self.last_spread / self.base_spread) ** 2))
            self._mog.setVarThreshold(self.cfg.var_threshold * widen)
        out = self._mog.apply(image, learningRate=float(self.cfg.learning_rate))
        fg = out == 255
        self.last_fraction = float(fg.mean())
        previous, self._previous_fraction = self._previous_fraction, self.last_fraction
        # Shake is sudden: only a jump in foreground is worth the test (large objects are not).
        if self.last_fraction > self.cfg.realign_fraction and self.last_fraction > 2.0 * previous:
            # The camera moved? The background, shifted by the same amount, would explain the frame.
            aligned = self._aligned_reference(small)
            if aligned is not None:
                mog, reference = self._mog, self.reference
                self._restart(aligned)
                moved = self._mog.apply(small, learningRate=float(self.cfg.learning_rate)) == 255
                if moved.mean() < 0.5 * self.last_fraction:
                    self.realignments += 1
                    self.last_fraction = float(moved.mean())
                    return moved
                self._mog, self.reference = mog, reference  # not a shift: keep the model
        if self.last_fraction > self.cfg.reset_fraction:
            # A change the gain and a shift cannot explain: start again from this frame.
            self._restart(small.astype(np.float32))
            self.resets += 1
            return np.zeros(self.model_size, bool)
        return fg

    def _aligned_reference(self, image: np.ndarray) -> np.ndarray | None:
        """The reference translated onto ``image`` (phase correlation), or ``None`` when no shift fits."""
        if self.reference is None:
            return None
        ref = cv2.cvtColor(np.clip(self.reference, 0, 255).astype(np.uint8), cv2.COLOR_RGB2GRAY).astype(np.float32)
        cur = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.float32)
        window = cv2.createHanningWindow(ref.shape[::-1], cv2.CV_32F)
        (dx, dy), response = cv2.phaseCorrelate(ref, cur, window)
        h, w = ref.shape
        if response < 0.1 or abs(dx) > w / 4 or abs(dy) > h / 4 or (abs(dx) < 0.5 and abs(dy) < 0.5):
            return None
        shift = np.float32([[1, 0, dx], [0, 1, dy]])
        moved = cv2.warpAffine(self.reference, shift, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=-1)
        # What the shift brings into view is unknown: take it from the frame.
        unseen = (moved < 0).any(axis=2)
        moved[unseen] = image[unseen]
        return moved

    def _restart(self, image: np.ndarray) -> None:
        cfg = self.cfg
        mog = cv2.createBackgroundSubtractorMOG2(history=cfg.history, varThreshold=cfg.var_threshold, detectShadows=cfg.shadows)
        mog.setNMixtures(cfg.mixtures)
        mog.setShadowThreshold(cfg.shadow_threshold)
        mog.setVarInit(self.variance)
        mog.setVarMin(min(_MIN_VARIANCE, self.variance))
        mog.apply(np.clip(image, 0, 255).astype(np.uint8), learningRate=1.0)
        self._mog = mog
        self.reference = image.astype(np.float32)

    def _gain(self, image: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Per-channel ``(gain, offset)`` ``[2, 3]`` with ``image ~ gain * reference + offset`` on the pixel grid.

        A camera's exposure control changes both (a bright object entering darkens the rest by a
        factor, or shifts the black level). Least squares, then again over the pixels within three
        robust deviations of the first fit, so objects and reflections do not bias it. A reference
        without contrast (a one-colour view) gets the median ratio and no offset.
        """
        a = image[self._grid].reshape(-1, 3).astype(np.float64)
        b = reference[self._grid].reshape(-1, 3).astype(np.float64)
        out = np.zeros((2, 3))
        out[0] = 1.0
        spreads = []
        self.last_spread = self.base_spread
        for c in range(3):
            x, y = b[:, c], a[:, c]
            if x.std() < 2.0:
                ok = x > 8.0
                out[0, c] = float(np.median(y[ok] / x[ok])) if ok.sum() >= 16 else 1.0
                continue
            keep = np.ones(x.shape, bool)
            g, o = 1.0, 0.0
            for _ in range(2):
                xk, yk = x[keep], y[keep]
                var = float(xk.var())
                if var < 1e-6:
                    break
                g = float(((xk - xk.mean()) * (yk - yk.mean())).mean() / var)
                o = float(yk.mean() - g * xk.mean())
                residual = np.abs(y - g * x - o)
                spread = float(np.median(residual))
                keep = residual <= 3.0 * 1.4826 * spread + 1e-6
            # A line that fits only a minority, or an implausible gain, is not a light change of
            # this view (the camera moved, or sees another scene): leave the frame as it is.
            if keep.mean() < 0.5 or not 0.2 <= g <= 5.0:
                return np.array([[1.0] * 3, [0.0] * 3], np.float32)
            out[:, c] = (g, o)
            spreads.append(spread)
        if spreads:
            self.last_spread = float(np.median(spreads))
        return out.astype(np.float32)
