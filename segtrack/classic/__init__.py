"""Training-free tracking for fixed cameras: background model, blobs, mean shift, JPDA and an EKF.

The method of "Combining Multiple Tracking Modalities for Vehicle Tracking in Traffic
Intersections" (Veeraraghavan and Papanikolopoulos), one stage per module, in data-flow order:
:mod:`~segtrack.classic.background` (adaptive mixture of Gaussians) ->
:mod:`~segtrack.classic.blobs` (morphology, connected components, oriented boxes) ->
:mod:`~segtrack.classic.motion` (a region whose pixels move two ways is cut in two) ->
:mod:`~segtrack.classic.colour` (a region of two side-by-side paints is cut in two; off by default) ->
:mod:`~segtrack.classic.classify` (car or pedestrian from size and shape) ->
:mod:`~segtrack.classic.tracker` (association: Hungarian or :mod:`~segtrack.classic.jpda`; the
:mod:`~segtrack.classic.meanshift` colour cue; the :mod:`~segtrack.classic.ekf` that fuses them).
:func:`track_classic_source` runs it over any source ``segtrack track`` reads and writes the same
outputs; no checkpoint, no training; :class:`~segtrack.classic.regions.RegionFinder` is the one path
through the region stages. :mod:`~segtrack.classic.tune` picks its knobs on labelled
sequences (``segtrack tune --method classic``).
"""

from segtrack.classic.background import BackgroundModel
from segtrack.classic.blobs import Blob, extract_blobs
from segtrack.classic.classify import classify_blob, classify_blobs
from segtrack.classic.config import ClassicConfig, ClassicConfigError
from segtrack.classic.ekf import PlaneEKF
from segtrack.classic.jpda import jpda_weights
from segtrack.classic.runner import resolve_config, track_classic_source
from segtrack.classic.tracker import ClassicTracker

__all__ = [
    "BackgroundModel",
    "Blob",
    "ClassicConfig",
    "ClassicConfigError",
    "ClassicTracker",
    "PlaneEKF",
    "classify_blob",
    "classify_blobs",
    "extract_blobs",
    "jpda_weights",
    "resolve_config",
    "track_classic_source",
]
