"""Stages 1-3 in one place: frame -> classified regions, the path every classic caller runs.

:class:`RegionFinder` holds one sequence's background model and optical-flow state and, per
frame, runs background (:mod:`~segtrack.classic.background`) -> connected regions
(:mod:`~segtrack.classic.blobs`) -> motion split (:mod:`~segtrack.classic.motion`, when a region
is large enough) -> colour split (:mod:`~segtrack.classic.colour`) -> classes
(:mod:`~segtrack.classic.classify`). ``segtrack track --method classic``, the tune, and the
benchmarks (``bench/classic_speed.py``, ``bench/classic_diagnose.py``) all call it, so what they
measure is what users run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np

from segtrack.classic.background import BackgroundModel
from segtrack.classic.blobs import Blob, extract_blobs
from segtrack.classic.classify import classify_blobs
from segtrack.classic.colour import split_by_colour
from segtrack.classic.config import ClassicConfig
from segtrack.classic.motion import MotionField, flow_window, split_by_motion


@dataclass
class Regions:
    """One frame's result: the background model's raw foreground (model size) and the classified regions."""

    foreground: np.ndarray
    blobs: list[Blob]


class RegionFinder:
    """Frame -> regions for one sequence of ``size`` ``(H, W)``; ``seconds`` adds up each stage's time."""

    def __init__(self, cfg: ClassicConfig, size: tuple[int, int]) -> None:
        self.cfg = cfg
        self.size = size
        self.background = BackgroundModel(cfg.background, size)
        self.motion = MotionField(cfg.split.flow_scale)
        self.seconds = {"background": 0.0, "blobs": 0.0, "split": 0.0}

    def bootstrap(self, images: list[np.ndarray]) -> None:
        """Start the background from the median of ``images`` (RGB ``uint8``; no-op when empty)."""
        t0 = time.perf_counter()
        if images:
            self.background.bootstrap(images)
        self.seconds["background"] += time.perf_counter() - t0

    def find(self, image: np.ndarray) -> Regions:
        """The classified regions of RGB ``image`` (``uint8 [H, W, 3]``)."""
        cfg, (h, w) = self.cfg, self.size
        t0 = time.perf_counter()
        foreground = self.background.apply(image)
        t1 = time.perf_counter()
        blobs = extract_blobs(foreground, (h, w), cfg.blobs)
        t2 = time.perf_counter()
        if cfg.split.enabled:
            classify_blobs(blobs, (h, w), cfg.classify)  # the motion split may leave pedestrians whole
            grey = cv2.cvtColor(self.background.resize(image), cv2.COLOR_RGB2GRAY)
            flow = self.motion.next(grey, flow_window(blobs, cfg.split, self.background.scale))
            blobs = split_by_motion(blobs, flow, cfg.split, self.background.scale)
        if cfg.colour_split.enabled:
            classify_blobs(blobs, (h, w), cfg.classify)  # the colour split cuts pedestrians side by side only
            blobs = split_by_colour(blobs, image, cfg.colour_split)
        classify_blobs(blobs, (h, w), cfg.classify)
        t3 = time.perf_counter()
        for key, value in zip(self.seconds, (t1 - t0, t2 - t1, t3 - t2)):
            self.seconds[key] += value
        return Regions(foreground, blobs)
