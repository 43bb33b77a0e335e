"""Streaming inference over videos, image folders and datasets, and the writers of its outputs.

Entry points: :func:`track_source` (network + tracker over a source, outputs written atomically)
and :func:`write_overlay_video` (render tracker output over frames, e.g. for the demo). See
:mod:`segtrack.inference.runner` for outputs, input size and window defaults.
"""

from segtrack.inference.progress import Progress
from segtrack.inference.runner import DEFAULT_WINDOW, default_keep, inference_size, track_source
from segtrack.inference.sources import (
    CorruptFrame,
    Frame,
    FrameSource,
    ImageFolderSource,
    SourceError,
    VideoSource,
    open_sources,
)
from segtrack.inference.windows import WindowPlan, iter_windows, plan_windows
from segtrack.inference.writers import (
    MotsTxtWriter,
    OverlayRenderer,
    OverlayVideoWriter,
    PngInstanceWriter,
    instance_map,
    track_color,
    write_overlay_video,
)

__all__ = [
    "CorruptFrame",
    "DEFAULT_WINDOW",
    "Frame",
    "FrameSource",
    "ImageFolderSource",
    "MotsTxtWriter",
    "OverlayRenderer",
    "OverlayVideoWriter",
    "PngInstanceWriter",
    "Progress",
    "SourceError",
    "VideoSource",
    "WindowPlan",
    "default_keep",
    "inference_size",
    "instance_map",
    "iter_windows",
    "open_sources",
    "plan_windows",
    "track_color",
    "track_source",
    "write_overlay_video",
]
