"""Streaming inference over videos, image folders and datasets, and the writers of its outputs.

Entry points: :func:`track_source` (network + tracker over a source, outputs written atomically)
and :func:`write_overlay_video` (render tracker output over frames, e.g. for the demo). See
:mod:`segtrack.inference.runner` for outputs and :mod:`segtrack.pipeline.streaming` for input size
and window defaults. :mod:`segtrack.inference.arguments` holds the command-line options of a run.

Names are resolved lazily, as in :mod:`segtrack.deploy`: the command-line modules declare their
options from :mod:`segtrack.inference.arguments` without importing torch, so that ``segtrack
track --help`` stays quick.
"""

from __future__ import annotations

from segtrack.utils.lazy import lazy_attributes

__getattr__, __all__ = lazy_attributes(__name__, {
    "segtrack.inference.progress": ("FrameProgress",),
    "segtrack.inference.runner": ("GeometryOptions", "OutputOptions", "report_run", "track_source"),
    "segtrack.inference.sources": (
        "CorruptFrame", "Frame", "FrameSource", "ImageFolderSource", "SourceError", "VideoSource", "open_sources",
        "sources_to_run",
    ),
    "segtrack.inference.writers": (
        "MotsTxtWriter", "OverlayRenderer", "OverlayVideoWriter", "PngInstanceWriter", "instance_map", "track_color",
        "write_overlay_video",
    ),
    # The input size rule and the window schedule live in segtrack.pipeline (shared with training).
    "segtrack.pipeline": (
        "DEFAULT_WINDOW", "StreamOptions", "WindowPlan", "default_keep", "inference_size", "iter_windows", "plan_windows",
    ),
})
