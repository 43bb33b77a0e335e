"""The glue between the network and the tracks, shared by inference, tuning and training.

A trained network and a sequence of frames become tracks and scores the same way wherever they
meet: ``segtrack track`` / ``infer.py`` (:mod:`segtrack.inference`), ``segtrack tune`` and the
validation epochs of training (:mod:`segtrack.training`) all call this package, which imports
neither of them.

- :mod:`~segtrack.pipeline.streaming`: :func:`stream_detections` (frames -> per-frame detections at
  the source size, windows with carried state), :class:`StreamSettings` (window / keep / offset /
  mask threshold, recorded in checkpoints), :func:`inference_size`, :func:`default_keep`.
- :mod:`~segtrack.pipeline.windows`: the overlapping-window schedule.
- :mod:`~segtrack.pipeline.detections`: :class:`DetectionCollector` / :class:`CompactDetections`
  (whole sequences of detections, masks as RLE) and :func:`score_floor`.
- :mod:`~segtrack.pipeline.scoring`: :func:`track_and_evaluate` (tracker + MOTS evaluation over
  collected frames), :func:`flatten_metrics` (the logged ``val/*`` names).
- :mod:`~segtrack.pipeline.network`: :class:`LoadedNetwork` (a network, its model config and its
  checkpoint's meta), :class:`NetworkSource` (what a run loads its network from),
  :class:`StreamOptions` (what a caller asks of the streaming: window, keep, mask threshold, input
  size, device, half), :func:`check_device` and :func:`resolve_tracker_config`.
- :mod:`~segtrack.pipeline.checkpoint`: :class:`CheckpointFile`, a checkpoint read when the run
  needs its network. Not imported here: it imports the network code (:mod:`segtrack.models`),
  which the exported-model runner never loads.
"""

from segtrack.pipeline.detections import CompactDetections, DetectionCollector, score_floor
from segtrack.pipeline.network import (
    LoadedNetwork,
    NetworkSource,
    StreamOptions,
    TrackerConfigLike,
    check_device,
    resolve_tracker_config,
)
from segtrack.pipeline.scoring import LOGGED_METRICS, flatten_metrics, load_ground_truth, run_tracker, track_and_evaluate
from segtrack.pipeline.streaming import (
    DEFAULT_MASK_THRESHOLD,
    DEFAULT_WINDOW,
    STREAMING_KEY,
    StreamSettings,
    default_keep,
    frame_detections,
    inference_size,
    stream_detections,
)
from segtrack.pipeline.windows import WindowPlan, check_window, iter_windows, plan_windows

__all__ = [
    "CompactDetections",
    "DEFAULT_MASK_THRESHOLD",
    "DEFAULT_WINDOW",
    "DetectionCollector",
    "LOGGED_METRICS",
    "LoadedNetwork",
    "NetworkSource",
    "STREAMING_KEY",
    "StreamOptions",
    "StreamSettings",
    "TrackerConfigLike",
    "WindowPlan",
    "check_device",
    "check_window",
    "default_keep",
    "flatten_metrics",
    "frame_detections",
    "inference_size",
    "iter_windows",
    "load_ground_truth",
    "plan_windows",
    "resolve_tracker_config",
    "run_tracker",
    "score_floor",
    "stream_detections",
    "track_and_evaluate",
]
