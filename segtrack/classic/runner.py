"""``track_classic_source``: the classic tracker over every sequence of a source, written like ``segtrack track``.

Same sources (:func:`segtrack.inference.sources.open_sources`: video file, image folder, KITTI
sequence folder, dataset root with a seqmap), same outputs (``<seq>.txt`` in KITTI MOTS format,
optional PNG instance maps, overlay video, ``run.seqmap``, ``summary.json``), same atomic output
folder, because the tracker emits the same :class:`segtrack.tracking.TrackedObject` stream.

Per sequence the first ``background.bootstrap_frames`` frames are held (the background starts
from their median), then every frame goes through :class:`~segtrack.classic.regions.RegionFinder` (background ->
blobs -> motion split, with optical flow against the previous frame when a region is large
enough -> colour split -> classes) -> tracker -> writers.
``summary.json`` has the network runner's keys where they apply (``frames``, ``fps``, ``tracks``,
``sequences`` with ``frames``, ``size``, ``tracks``, ``objects``, ``skipped_frames``,
``frames_lost``, ``ended_early``, ``outputs``), plus ``method: "classic"``, the resolved
``config``, per sequence ``track_lengths`` (frames output per track id), ``background_resets``
``background_realignments`` and ``stage_seconds`` (background, blobs with both splits and the
classes, tracker, writers).
"""

from __future__ import annotations

import os
import time
from contextlib import ExitStack
from itertools import chain, islice
from pathlib import Path
from typing import Any, Sequence


from segtrack.classic.config import ClassicConfig
from segtrack.classic.regions import RegionFinder
from segtrack.classic.tracker import ClassicTracker, DelayedFrames
from segtrack.data import CAR, CLASS_NAMES, PEDESTRIAN
from segtrack.inference.progress import FrameProgress
from segtrack.inference.run_summary import add_sequence, finish_run, input_paths
from segtrack.inference.sources import CorruptFrame, FrameSource, sources_to_run
from segtrack.inference.writers import MotsTxtWriter, OverlayRenderer, OverlayVideoWriter, PngInstanceWriter
from segtrack.utils.atomic import atomic_directory, check_outside_inputs, check_replaceable_folder



def resolve_config(config: ClassicConfig | dict | str | os.PathLike | None) -> ClassicConfig:
    """A ``ClassicConfig`` from itself, a dict, a YAML path, or ``None`` (the defaults)."""
    if config is None:
        return ClassicConfig()
    if isinstance(config, ClassicConfig):
        config.validate()
        return config
    if isinstance(config, dict):
        return ClassicConfig.from_dict(config)
    return ClassicConfig.from_yaml(config)


def track_classic_source(
    source: str | os.PathLike | Sequence[FrameSource],
    out_dir: str | os.PathLike,
    config: ClassicConfig | dict | str | os.PathLike | None = None,
    write_png: bool = False,
    write_video: bool = True,
    trajectories: bool = False,
    overwrite: bool = False,
    seqmap: str | os.PathLike | None = None,
    progress: bool = True,
    max_frames: int | None = None,
) -> dict[str, Any]:
    """Track every sequence of ``source`` with the classic tracker; write the outputs to ``out_dir``.

    ``config``: a :class:`ClassicConfig`, its dict, a YAML path or ``None``. Other arguments as in
    :func:`segtrack.inference.track_source`. Returns the summary also written to
    ``out_dir/summary.json``. Raises ``FileExistsError``, ``FileNotFoundError`` or ``ValueError``
    (bad source, config or option); ``out_dir`` is then left as it was.
    """
    out_path = Path(out_dir)
    inputs = [*input_paths(source), seqmap, config if isinstance(config, (str, os.PathLike)) else None]
    check_outside_inputs(out_path, inputs)
    check_replaceable_folder(out_path, overwrite)
    cfg = resolve_config(config)
    sources = sources_to_run(source, seqmap, max_frames)
    started = time.perf_counter()
    summary: dict[str, Any] = {
        "method": "classic",
        "frames": 0,
        "fps": 0.0,
        "tracks": {"car": 0, "pedestrian": 0},
        "sequences": {},
        "config": cfg.to_dict(),
    }
    with atomic_directory(out_path, overwrite=overwrite, inputs=inputs) as tmp:
        for src in sources:
            seq = _run_sequence(src, tmp, cfg, write_png, write_video, trajectories, progress)
            add_sequence(summary, src.name, seq)
        finish_run(tmp, summary, started)
    return summary


def _run_sequence(
    src: FrameSource, out: Path, cfg: ClassicConfig, write_png: bool, write_video: bool, trajectories: bool, show_progress: bool
) -> dict[str, Any]:
    bar = FrameProgress(src.name, src.expected_frames(), enabled=show_progress)

    def on_corrupt(source: FrameSource, item: CorruptFrame) -> None:
        # Warnings are printed with or without the bar.
        bar.message(f"warning: {source.path}: frame {item.index} skipped: {item.reason}")

    src.on_corrupt = on_corrupt
    outputs = {"txt": f"{src.name}.txt"}
    if write_png:
        outputs["png"] = f"instances/{src.name}"
    if write_video:
        outputs["video"] = f"{src.name}_overlay.mp4"
    renderer = OverlayRenderer(trajectories=trajectories)
    lengths: dict[int, int] = {}
    classes: dict[int, int] = {}
    stages = {"background": 0.0, "blobs": 0.0, "tracker": 0.0, "writers": 0.0}
    frames_done = objects_written = 0
    first_frame = last_frame = None
    size: tuple[int, int] | None = None
    finder: RegionFinder | None = None
    tracker = ClassicTracker(cfg.tracker)
    started = time.perf_counter()
    with ExitStack() as stack:
        txt = stack.enter_context(MotsTxtWriter(out / outputs["txt"]))
        png = PngInstanceWriter(out / outputs["png"]) if write_png else None
        video: OverlayVideoWriter | None = None
        delay = DelayedFrames(tracker.lag)

        def write(frame: Any, tracked: list) -> None:
            nonlocal objects_written, video, first_frame, last_frame
            h, w = frame.size
            objects_written += txt.write_frame(frame.index, tracked, h, w)
            for obj in tracked:
                lengths[obj.track_id] = lengths.get(obj.track_id, 0) + 1
                classes[obj.track_id] = int(obj.class_id)
            if png is not None:
                png.write_frame(frame.index, tracked, h, w)
            if write_video:
                if video is None:
                    video = stack.enter_context(OverlayVideoWriter(out / outputs["video"], src.fps, (h, w)))
                video.write(renderer.render(frame.image, tracked))
            if first_frame is None:
                first_frame = frame.index
            last_frame = frame.index

        frames = iter(src)
        # The background starts from the median of the first frames, so hold them first.
        held = list(islice(frames, max(1, cfg.background.bootstrap_frames)))
        for frame in chain(held, frames):
            if finder is None:
                size = frame.size
                finder = RegionFinder(cfg, size)
                finder.bootstrap([f.image for f in held] if cfg.background.bootstrap_frames > 0 else [])
                # Rebound, not cleared: the chain still yields them, then lets them go.
                held = []
            blobs = finder.find(frame.image).blobs
            t2 = time.perf_counter()
            tracked = tracker.update(frame.image, blobs)
            t3 = time.perf_counter()
            for ready, objects in delay.push(frame, tracked, tracker.backfilled):
                write(ready, objects)
            stages["tracker"] += t3 - t2
            stages["writers"] += time.perf_counter() - t3
            frames_done += 1
            bar.update()
        t3 = time.perf_counter()
        for ready, objects in delay.flush():
            write(ready, objects)
        stages["writers"] += time.perf_counter() - t3
    bar.close()
    elapsed = time.perf_counter() - started
    if finder is not None:
        stages["background"] = finder.seconds["background"]
        stages["blobs"] = finder.seconds["blobs"] + finder.seconds["split"]
    return {
        "frames": frames_done,
        "first_frame": first_frame,
        "last_frame": last_frame,
        "frames_expected": src.expected_frames(),
        "size": list(size) if size is not None else None,
        "fps": frames_done / elapsed if elapsed > 0 else 0.0,
        "tracks": {CLASS_NAMES[c]: sum(1 for k in classes.values() if k == c) for c in (CAR, PEDESTRIAN)},
        "objects": objects_written,
        "track_lengths": {str(k): v for k, v in sorted(lengths.items())},
        "background_resets": finder.background.resets if finder is not None else 0,
        "background_realignments": finder.background.realignments if finder is not None else 0,
        "stage_seconds": stages,
        "skipped_frames": [{"index": c.index, "reason": c.reason} for c in src.corrupt],
        "frames_lost": len(src.corrupt) + (src.ended_early.lost if src.ended_early is not None else 0),
        "ended_early": src.ended_early._asdict() if src.ended_early is not None else None,
        "outputs": outputs,
    }
