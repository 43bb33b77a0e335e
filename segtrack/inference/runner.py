"""Streaming inference: network + tracker over each sequence of a source, written as it goes.

:func:`track_source` is the one entry point (``infer.py`` / ``segtrack track`` wrap it). For each
sequence of the source (see :mod:`segtrack.inference.sources`) it

1. streams its frames through the network with :func:`segtrack.pipeline.stream_detections`
   (the loop validation and ``segtrack tune`` run too: frames resized once to the network's input
   size, overlapping windows with the recurrent state carried, detections mapped back to the
   source resolution);
2. tracks each emitted frame's detections with a fresh :class:`segtrack.tracking.Tracker`, and
   writes the frame (txt line(s), optional PNG map, overlay video frame) before dropping it.

At most one window of frames is held, so memory stays flat however long the video is.

With :class:`GeometryOptions` (``segtrack track --geometry CALIB [--poses POSES] [--right-source
PATH]``) each tracked
frame also goes through a :class:`segtrack.geometry.stage.GeometryStage` (one per sequence):
distance, 3D position and driver warnings of every tracked mask, written to
``<seq>_warnings.json``, summarised under the sequence's ``"geometry"`` in ``summary.json`` and
drawn on the overlay video. With a right camera the depth comes from stereo where the mask has
valid disparities. Calibration, poses, config and right sources are read and checked before the
network loads; frames of another size than the calibration's stop the run with both sizes.

Input size and windows: see :mod:`segtrack.pipeline.streaming`. The window defaults to the one
the checkpoint was trained with (recorded in it), else 8 frames; ``keep`` and the emitted band's
offset follow the temporal module. Outputs are always written at the source resolution.

Corrupt frames are reported on stderr and skipped (see :mod:`segtrack.inference.sources`): the
txt has no lines for them and later frames keep their true indices; the overlay video leaves them
out; ``summary.json`` lists them. The whole output folder is built with
:func:`segtrack.utils.atomic.atomic_directory`: on any error nothing is left half-written.

``summary.json``::

    {"frames": int, "fps": float, "tracks": {"car": int, "pedestrian": int},
     "sequences": {"<seq>": {"frames": int, "frames_expected": int | null, "size": [H, W],
                             "input_size": [h, w], "fps": float, "network_fps": float,
                             "tracks": {"car": int, "pedestrian": int}, "objects": int,
                             "skipped_frames": [{"index": int, "reason": str}], "frames_lost": int,
                             "ended_early": {"last_frame_read": int, "expected": int, "lost": int} | null,
                             "outputs": {...},
                             "geometry": {"calib": str, "poses": str | null,
                                          "right_source": str | null, "closest_distance": {"<track id>": float},
                                          "warning_events": {"<kind>": int}}}},
     "window": int, "keep": int, "offset": int, "mask_threshold": float, "device": str, "half": bool,
     "checkpoint": str | null, "model": {"temporal": str, "backbone_depth": int, ...},
     "tracker": {...}}

``fps`` counts everything (decoding, network, tracking, writing); ``network_fps`` is emitted
frames per second of network time (overlapping windows make it lower than the per-call rate).
``frames`` counts the frames read and tracked; ``frames_lost`` every frame of the sequence that
was not (the skipped ones plus, for a video whose decoding stopped before its announced length,
the ``ended_early.lost`` frames after ``ended_early.last_frame_read``), so ``frames + frames_lost
== frames_expected`` whenever the source announces its length. ``ended_early`` is ``null`` unless
the sequence stopped early (see :class:`segtrack.inference.sources.EarlyEnd`). ``geometry`` (and
``outputs.warnings``) appear only with :class:`GeometryOptions`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import os
import sys
import time
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

from segtrack.data.mots_objects import CAR, CLASS_NAMES, PEDESTRIAN
from segtrack.geometry.calib import CameraIntrinsics, read_calib
from segtrack.geometry.config import GeometryConfig
from segtrack.geometry.draw import draw_geometry
from segtrack.geometry.poses import read_poses
from segtrack.geometry.stage import GeometryStage, ObjectGeometry
from segtrack.geometry.stereo import StereoMatcher
from segtrack.inference.progress import FrameProgress
from segtrack.inference.run_summary import add_sequence, finish_run, input_paths
from segtrack.inference.sources import CorruptFrame, EarlyEnd, Frame, FrameSource, ImageFolderSource, sources_to_run
from segtrack.inference.writers import MotsTxtWriter, OverlayRenderer, OverlayVideoWriter, PngInstanceWriter
from segtrack.pipeline import (
    LoadedNetwork,
    NetworkSource,
    StreamOptions,
    StreamSettings,
    TrackerConfigLike,
    resolve_tracker_config,
    score_floor,
    stream_detections,
)
from segtrack.tracking import TrackedObject, Tracker, TrackerConfig
from segtrack.utils.atomic import atomic_directory, check_outside_inputs, check_replaceable_folder
from segtrack.utils.memory import map_large_buffers

if TYPE_CHECKING:  # the exported-model runner streams without importing the network code
    from segtrack.models.config import ModelConfig

@dataclass(frozen=True)
class OutputOptions:
    """Where a run writes and what: ``folder`` gets ``<seq>.txt``, ``run.seqmap`` and
    ``summary.json`` always, ``instances/<seq>/<frame:06d>.png`` maps with ``png``, and
    ``<seq>_overlay.mp4`` with ``video`` (each track's recent path drawn with ``trajectories``).
    ``overwrite`` replaces a folder a previous run wrote (anything else is refused)."""

    folder: str | os.PathLike
    png: bool = False
    video: bool = True
    trajectories: bool = False
    overwrite: bool = False


@dataclass(frozen=True)
class GeometryOptions:
    """Road geometry of the tracks: ``calib`` is a calibration file (one camera for every
    sequence) or a folder of ``<seq>.yaml`` (the KITTI tracking layout); ``poses`` likewise a pose
    file or a folder of ``<seq>.txt`` (world positions; optional); ``config`` a geometry YAML
    (default: the values of ``configs/geometry/default.yaml``); ``right`` the right camera's
    frames for stereo depth: a video or image folder beside a single left sequence, or a dataset
    root whose ``image_03/<seq>`` folders hold them (KITTI); right frames pair with the left ones
    by frame index."""

    calib: str | os.PathLike
    poses: str | os.PathLike | None = None
    config: str | os.PathLike | None = None
    right: str | os.PathLike | None = None

    def paths(self) -> list[str | os.PathLike]:
        return [p for p in (self.calib, self.poses, self.config, self.right) if p is not None]


class RightFrames:
    """The right camera's frames of one sequence, read in step with the left ones: at most one
    right frame is held, and frames the left sequence does not reach are read past."""

    def __init__(self, source: FrameSource) -> None:
        self.source = source
        self._frames = iter(source)
        self._frame: Frame | None = None

    def get(self, index: int, size: tuple[int, int]) -> np.ndarray:
        """The right image of frame ``index`` (``uint8 [H, W, 3]`` RGB); ``size`` is the left ``(H, W)``."""
        while self._frame is None or self._frame.index < index:
            self._frame = next(self._frames, None)
            if self._frame is None:
                raise ValueError(f"{self.source.path}: the right source ended before frame {index} of the left one")
        if self._frame.index != index:
            raise ValueError(f"{self.source.path}: no right frame {index} (missing or skipped), the left sequence has one")
        if self._frame.size != size:
            raise ValueError(
                f"{self.source.path}: right frame {index} is {self._frame.size[1]}x{self._frame.size[0]} but the left one "
                f"is {size[1]}x{size[0]} (width x height)"
            )
        return self._frame.image


@dataclass(frozen=True)
class SequenceGeometryFiles:
    """What one sequence's geometry stage is built from (read and checked before the run)."""

    calib_path: Path
    camera: CameraIntrinsics
    poses_path: Path | None
    poses: np.ndarray | None


def track_source(
    network: NetworkSource,
    source: str | os.PathLike | Sequence[FrameSource],
    outputs: OutputOptions,
    stream: StreamOptions = StreamOptions(),
    tracker_config: TrackerConfigLike = None,
    *,
    seqmap: str | os.PathLike | None = None,
    max_frames: int | None = None,
    progress: bool = True,
    geometry: GeometryOptions | None = None,
) -> dict[str, Any]:
    """Run ``network`` + tracker over every sequence of ``source``; write what ``outputs`` asks.

    Args:
        network: a checkpoint (:class:`segtrack.pipeline.checkpoint.CheckpointFile`, loaded after
            the outputs, options and sources passed their checks) or a network in memory
            (:class:`~segtrack.pipeline.LoadedNetwork`: module, model config, checkpoint meta).
        source: a video file, image folder, KITTI sequence folder or dataset root (with
            ``seqmap``: the sequences and frame ranges to run), or a list of :class:`FrameSource`.
        outputs: the output folder and the optional outputs (:class:`OutputOptions`).
        stream: window, keep, mask threshold, input size, device and half
            (:class:`~segtrack.pipeline.StreamOptions`; its ``None`` values come from the
            checkpoint's record, else the defaults).
        tracker_config: a ``TrackerConfig``, its dict, a YAML path, or ``None``: the tracker
            config stored in the checkpoint if there is one, else ``TrackerConfig()`` (Track
            R-CNN's values, as in ``configs/tracker/default.yaml``).
        max_frames: read at most this many frames of each sequence.
        progress: draw a progress bar per sequence on stderr (warnings are printed either way).
        geometry: road geometry of the tracks (:class:`GeometryOptions`), or ``None`` (no
            geometry; the outputs are then exactly those of a run without it).

    Returns the summary dict also written to ``outputs.folder/summary.json``.
    Raises ``FileExistsError``, ``FileNotFoundError``, ``ValueError`` (bad sources, checkpoints,
    options); the output folder is then left as it was.
    """
    out_path = Path(outputs.folder)
    # Refused before any work: an output over one of the inputs, or over something segtrack did
    # not write (see segtrack.utils.atomic).
    tracker_file = [tracker_config] if isinstance(tracker_config, (str, os.PathLike)) else []
    inputs = [*input_paths(source), seqmap, network.path, *tracker_file, *(geometry.paths() if geometry else [])]
    check_outside_inputs(out_path, inputs)
    check_replaceable_folder(out_path, outputs.overwrite)
    stream.check()
    sources = sources_to_run(source, seqmap, max_frames)
    geometry_config: GeometryConfig | None = None
    geometry_files: dict[str, SequenceGeometryFiles] = {}
    right_sources: dict[str, FrameSource] = {}
    if geometry is not None:
        # Every file read now, so that a missing or bad one stops the run before the network loads.
        geometry_config = GeometryConfig() if geometry.config is None else GeometryConfig.from_yaml(geometry.config)
        geometry_files = {src.name: sequence_geometry_files(geometry, src.name) for src in sources}
        if geometry.right is not None:
            right_sources = right_sources_for(geometry.right, sources, max_frames)
            for name, files in geometry_files.items():
                if files.camera.baseline is None:
                    raise ValueError(f"{files.calib_path}: Camera.bf: missing; --right-source needs the stereo baseline "
                                     f"times fx (sequence {name})")
    loaded = network.load()
    tracker_cfg = resolve_tracker_config(tracker_config, loaded.recorded_tracker)
    settings = stream.settings(loaded)

    net = loaded.module.to(stream.device).eval()
    started = time.perf_counter()
    summary: dict[str, Any] = {
        "frames": 0,
        "fps": 0.0,
        "tracks": {"car": 0, "pedestrian": 0},
        "sequences": {},
        "window": settings.window,
        "keep": settings.keep,
        "offset": settings.offset,
        "mask_threshold": settings.mask_threshold,
        "device": str(stream.device),
        "half": bool(stream.half),
        "checkpoint": loaded.path,
        "model": _model_summary(loaded.config),
        "tracker": tracker_cfg.to_dict(),
    }
    with atomic_directory(out_path, overwrite=outputs.overwrite, inputs=inputs) as tmp:
        for src in sources:
            stage = None
            if geometry_config is not None:
                files = geometry_files[src.name]
                stereo = StereoMatcher() if src.name in right_sources else None
                stage = GeometryStage(geometry_config, files.camera, files.poses, stereo)
            right = RightFrames(right_sources[src.name]) if src.name in right_sources else None
            seq = _run_sequence(LoadedNetwork(net, loaded.config), src, tmp, outputs, tracker_cfg, settings, stream,
                                progress, stage, geometry_files.get(src.name), right)
            add_sequence(summary, src.name, seq)
        finish_run(tmp, summary, started)
    return summary


def report_run(prog: str, out: str | os.PathLike, source: str | os.PathLike, summary: dict[str, Any], strict: bool) -> int:
    """Print what a run wrote (stdout) and one warning per sequence that ended early (stderr);
    return 1 (the command's exit code) when ``strict`` and any frame was lost (early end or
    skipped corrupt frames), else 0."""
    sequences = summary["sequences"]
    skipped = sum(len(s["skipped_frames"]) for s in sequences.values())
    note = f", {skipped} corrupt frame(s) skipped" if skipped else ""
    print(
        f"wrote {out}: {len(sequences)} sequence(s), {summary['frames']} frames, "
        f"{summary['tracks']['car']} car / {summary['tracks']['pedestrian']} pedestrian tracks, "
        f"{summary['fps']:.2f} fps{note}",
        file=sys.stdout,
    )
    for name, seq in sequences.items():
        if seq["ended_early"]:
            where = source if len(sequences) == 1 else f"{source} (sequence {name})"
            print(EarlyEnd(**seq["ended_early"]).warning(where, seq["frames"]), file=sys.stderr)
    lost = sum(seq["frames_lost"] for seq in sequences.values())
    if strict and lost:
        print(f"{prog}: error: --strict: {lost} frame(s) of {source} lost (outputs written, see summary.json)", file=sys.stderr)
        return 1
    return 0


def sequence_geometry_files(options: GeometryOptions, sequence: str) -> SequenceGeometryFiles:
    """The calibration (and poses) of ``sequence``: the file itself, or ``<folder>/<sequence>.yaml``
    (``.txt`` for poses); raises ``FileNotFoundError`` naming the folder and the sequence, or the
    readers' errors (file and field)."""
    calib_path = _sequence_file(options.calib, sequence, ".yaml", "calibration", "--geometry")
    poses_path = None if options.poses is None else _sequence_file(options.poses, sequence, ".txt", "pose file", "--poses")
    return SequenceGeometryFiles(
        calib_path, read_calib(calib_path), poses_path, None if poses_path is None else read_poses(poses_path)
    )


def right_sources_for(right: str | os.PathLike, left: Sequence[FrameSource], max_frames: int | None) -> dict[str, FrameSource]:
    """The right camera's source of each left sequence (by name): ``right/image_03/<seq>`` for a
    dataset root with ``image_03/``, else ``right`` opened as a source (a video or an image
    folder), which pairs with a single left sequence only."""
    path = Path(right)
    if (path / "image_03").is_dir():
        found: dict[str, FrameSource] = {}
        for src in left:
            folder = path / "image_03" / src.name
            if not folder.is_dir():
                raise FileNotFoundError(f"{path / 'image_03'}: no right images for sequence {src.name} (--right-source; expected {folder})")
            found[src.name] = ImageFolderSource(folder, src.name, max_frames=max_frames)
        return found
    sources = sources_to_run(path, None, max_frames)
    if len(sources) != 1 or len(left) != 1:
        raise ValueError(f"{path}: --right-source pairs one right sequence with one left one (got {len(sources)} right, "
                         f"{len(left)} left); for a dataset root give one with image_03/<seq>")
    return {left[0].name: sources[0]}


def _sequence_file(path: str | os.PathLike, sequence: str, suffix: str, what: str, flag: str) -> Path:
    path = Path(path)
    if not path.is_dir():
        return path  # a single file, for every sequence (its reader says if it is missing)
    candidate = path / f"{sequence}{suffix}"
    if not candidate.is_file():
        raise FileNotFoundError(f"{path}: no {what} for sequence {sequence} ({flag} folder; expected {candidate.name})")
    return candidate


def geometry_frame(
    stage: GeometryStage, frame: int, tracked: Sequence[TrackedObject], size: tuple[int, int],
    left: np.ndarray | None = None, right: np.ndarray | None = None,
) -> tuple[list[ObjectGeometry], np.ndarray, list[int]]:
    """One tracked frame through the geometry stage: ``(objects, masks [N, H, W], track ids)``.

    ``size`` is the frame's ``(H, W)``; the masks are the objects' full-frame masks, the classes
    their names (``car``, ``pedestrian``; the stage leaves other classes out); ``left`` and
    ``right`` the stereo pair for a stage with a matcher.
    """
    h, w = size
    ids = [int(obj.track_id) for obj in tracked]
    names = [CLASS_NAMES.get(int(obj.class_id), str(obj.class_id)) for obj in tracked]
    masks = np.stack([obj.mask for obj in tracked]) if tracked else np.zeros((0, h, w), bool)
    return stage.process(frame, ids, names, masks, left, right), masks, ids


def _model_summary(cfg: ModelConfig) -> dict[str, Any]:
    keys = ("backbone_depth", "pono_stages", "temporal", "temporal_layers", "association_source", "min_size", "max_size")
    return {k: getattr(cfg, k) for k in keys if hasattr(cfg, k)}


def _run_sequence(
    network: LoadedNetwork,
    src: FrameSource,
    out: Path,
    outputs: OutputOptions,
    tracker_cfg: TrackerConfig,
    settings: StreamSettings,
    stream: StreamOptions,
    show_progress: bool,
    stage: GeometryStage | None = None,
    geometry_files: SequenceGeometryFiles | None = None,
    right: RightFrames | None = None,
) -> dict[str, Any]:
    # Frame-sized buffers must not fragment the heap, or peak memory grows with the video's
    # length (see segtrack.utils.memory).
    map_large_buffers()
    bar = FrameProgress(src.name, src.expected_frames(), enabled=show_progress)

    def on_corrupt(source: FrameSource, item: CorruptFrame) -> None:
        bar.message(f"warning: {source.path}: frame {item.index} skipped: {item.reason}")

    src.on_corrupt = on_corrupt
    tracker = Tracker(tracker_cfg)
    renderer = OverlayRenderer(trajectories=outputs.trajectories)
    track_ids: dict[int, set[int]] = {CAR: set(), PEDESTRIAN: set()}
    info: dict[str, Any] = {}
    frames_done = 0
    first_frame: int | None = None
    last_frame: int | None = None
    started = time.perf_counter()
    files = {"txt": f"{src.name}.txt"}
    if outputs.png:
        files["png"] = f"instances/{src.name}"
    if outputs.video:
        files["video"] = f"{src.name}_overlay.mp4"
    if stage is not None:
        files["warnings"] = f"{src.name}_warnings.json"

    with ExitStack() as stack:
        stack.callback(bar.close)
        txt = stack.enter_context(MotsTxtWriter(out / files["txt"]))
        png = PngInstanceWriter(out / files["png"]) if outputs.png else None
        video: OverlayVideoWriter | None = None
        objects_written = 0
        # the tracker never uses a detection below its floor: the network skips their masks
        for frame, dets in stream_detections(
            network.module, network.config, src, settings.window, settings.keep, settings.offset, stream.device,
            stream.half, stream.input_size, settings.mask_threshold, info, min_score=score_floor(tracker_cfg),
        ):
            h, w = frame.size
            if stage is not None and (w, h) != (stage.camera.width, stage.camera.height):
                calib = geometry_files.calib_path if geometry_files is not None else "the calibration"
                raise ValueError(
                    f"{calib}: the calibration is for {stage.camera.width}x{stage.camera.height} images but the frames "
                    f"of {src.path} are {w}x{h} (width x height)"
                )
            tracked = tracker.update(dets)
            objects: list[ObjectGeometry] = []
            if stage is not None:
                if stage.poses is not None and frame.index >= len(stage.poses) and geometry_files is not None:
                    raise ValueError(f"{geometry_files.poses_path}: {len(stage.poses)} poses (one per frame) but "
                                     f"{src.path} has a frame {frame.index}")
                pair: tuple[np.ndarray | None, np.ndarray | None] = (None, None)
                if right is not None and tracked:
                    # SGBM on grey images: the colour cost triples its time for little gain on roads.
                    pair = (cv2.cvtColor(frame.image, cv2.COLOR_RGB2GRAY),
                            cv2.cvtColor(right.get(frame.index, (h, w)), cv2.COLOR_RGB2GRAY))
                objects, masks, ids = geometry_frame(stage, frame.index, tracked, (h, w), *pair)
            objects_written += txt.write_frame(frame.index, tracked, h, w)
            for obj in tracked:
                track_ids.setdefault(int(obj.class_id), set()).add(int(obj.track_id))
            if png is not None:
                png.write_frame(frame.index, tracked, h, w)
            if outputs.video:
                if video is None:
                    video = stack.enter_context(OverlayVideoWriter(out / files["video"], src.fps, (h, w)))
                image = renderer.render(frame.image, tracked)
                if objects:
                    # draw_geometry's colours are BGR, the overlay frames RGB.
                    bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
                    draw_geometry(bgr, masks, objects, ids)
                    image = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
                video.write(image)
            frames_done += 1
            if first_frame is None:
                first_frame = frame.index
            last_frame = frame.index
            bar.update()
        if stage is not None:
            stage.write_warnings(out / files["warnings"], src.name)
    elapsed = time.perf_counter() - started
    result: dict[str, Any] = {
        "frames": frames_done,
        "first_frame": first_frame,
        "last_frame": last_frame,
        "frames_expected": src.expected_frames(),
        "size": list(info["size"]) if "size" in info else None,
        "input_size": list(info["input"]) if "input" in info else None,
        "fps": frames_done / elapsed if elapsed > 0 else 0.0,
        "network_fps": frames_done / info["net_seconds"] if info.get("net_seconds") else 0.0,
        "tracks": {CLASS_NAMES[c]: len(track_ids.get(c, ())) for c in (CAR, PEDESTRIAN)},
        "objects": objects_written,
        "skipped_frames": [{"index": c.index, "reason": c.reason} for c in src.corrupt],
        "frames_lost": len(src.corrupt) + (src.ended_early.lost if src.ended_early is not None else 0),
        "ended_early": src.ended_early._asdict() if src.ended_early is not None else None,
        "outputs": files,
    }
    if stage is not None and geometry_files is not None:
        result["geometry"] = {
            "calib": str(geometry_files.calib_path),
            "poses": None if geometry_files.poses_path is None else str(geometry_files.poses_path),
            "right_source": None if right is None else str(right.source.path),
            **stage.summary(),
        }
    return result

