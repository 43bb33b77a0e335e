"""Frames per second of the classic fixed-camera tracker, stage by stage, on a real video.

    python bench/classic_speed.py [--video ../shared/data/videos/car-detection.mp4] [--config YAML]
        [--frames N] [--set section.key=value ...] [--baseline-set section.key=value ...] [--json]

Decodes the video once into memory (decoding is timed on its own), then runs background ->
blobs -> motion and colour splits -> classes -> tracker over the frames and, separately, the writers of ``segtrack track``
(KITTI MOTS txt lines and the overlay video frame). Prints ms/frame per stage and frames/s of
the tracker alone (wall clock, and by the process's CPU time, which stays meaningful when
other programs share the cores) and with the writers, with the number of tracks and their lengths.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import yaml

from segtrack.classic import ClassicConfig, ClassicTracker
from segtrack.classic.regions import RegionFinder
from segtrack.classic.tracker import DelayedFrames
from segtrack.inference.writers import MotsTxtWriter, OverlayRenderer, OverlayVideoWriter

def track_frames(frames: list[np.ndarray], cfg: ClassicConfig) -> dict:
    """Background -> blobs -> motion and colour splits, classes -> tracker over ``frames``, each stage timed."""
    h, w = frames[0].shape[:2]
    finder = RegionFinder(cfg, (h, w))
    t0 = time.perf_counter()
    finder.bootstrap(frames[: cfg.background.bootstrap_frames])
    bootstrap = time.perf_counter() - t0
    finder.seconds["background"] = 0.0
    tracker = ClassicTracker(cfg.tracker)
    delay = DelayedFrames(tracker.lag)  # with tracker.backfill, outputs reach back n_init - 1 frames
    tracker_s = 0.0
    cpu_start = time.process_time()
    outputs = []
    for index, image in enumerate(frames):
        blobs = finder.find(image).blobs
        a = time.perf_counter()
        tracked = tracker.update(image, blobs)
        outputs += [ready for _, ready in delay.push(index, tracked, tracker.backfilled)]
        tracker_s += time.perf_counter() - a
    outputs += [ready for _, ready in delay.flush()]
    lengths: dict[int, int] = {}
    for tracked in outputs:
        for obj in tracked:
            lengths[obj.track_id] = lengths.get(obj.track_id, 0) + 1
    # CPU time of this process: what the stages cost when other programs share the cores.
    cpu = time.process_time() - cpu_start
    times = {**finder.seconds, "tracker": tracker_s}
    return {"times": times, "outputs": outputs, "lengths": lengths, "background": finder.background,
            "bootstrap_s": bootstrap, "cpu_s": cpu}


SHARED = Path(os.environ.get("SEGTRACK_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--video", default=str(SHARED / "videos" / "car-detection.mp4"))
    parser.add_argument("--config", default=None)
    parser.add_argument("--frames", type=int, default=None, help="at most this many frames")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    parser.add_argument("--baseline-set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="also run the config with these overrides in the same process (e.g. split.enabled=false) "
                             "and print the speed ratio")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    data = (yaml.safe_load(Path(args.config).read_text()) if args.config else None) or {}
    for item in args.set:
        key, _, value = item.partition("=")
        section, _, name = key.partition(".")
        data.setdefault(section, {})[name] = yaml.safe_load(value)
    cfg = ClassicConfig.from_dict(data)
    cv2.setNumThreads(1)

    cap = cv2.VideoCapture(args.video)
    if not cap.isOpened():
        print(f"classic_speed: error: {args.video}: cannot open the video", file=sys.stderr)
        return 2
    frames = []
    cpu0 = time.process_time()
    t0 = time.perf_counter()
    while args.frames is None or len(frames) < args.frames:
        ok, bgr = cap.read()
        if not ok:
            break
        frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    decode = time.perf_counter() - t0
    cpu_decode = time.process_time() - cpu0
    cap.release()
    if not frames:
        print(f"classic_speed: error: {args.video}: no frames", file=sys.stderr)
        return 2
    h, w = frames[0].shape[:2]
    run = track_frames(frames, cfg)
    times, outputs, lengths, background = run["times"], run["outputs"], run["lengths"], run["background"]
    bootstrap, cpu_tracker = run["bootstrap_s"], run["cpu_s"]
    baseline = None
    if args.baseline_set:
        base_data = {k: dict(v) for k, v in data.items()}
        for item in args.baseline_set:
            key, _, value = item.partition("=")
            section, _, name = key.partition(".")
            base_data.setdefault(section, {})[name] = yaml.safe_load(value)
        baseline = track_frames(frames, ClassicConfig.from_dict(base_data))
    writers = {"txt": 0.0, "overlay": 0.0}
    cpu_writers = time.process_time()
    with tempfile.TemporaryDirectory() as tmp:
        renderer = OverlayRenderer()
        with MotsTxtWriter(Path(tmp) / "v.txt") as txt, OverlayVideoWriter(Path(tmp) / "v.mp4", 25.0, (h, w)) as video:
            for index, (image, tracked) in enumerate(zip(frames, outputs)):
                a = time.perf_counter()
                txt.write_frame(index, tracked, h, w)
                b = time.perf_counter()
                video.write(renderer.render(image, tracked))
                writers["txt"] += b - a
                writers["overlay"] += time.perf_counter() - b

    cpu_writers = time.process_time() - cpu_writers
    n = len(frames)
    track_s = sum(times.values())
    result = {
        "video": str(args.video),
        "frames": n,
        "size": [h, w],
        "model_size": list(background.model_size),
        "ms_per_frame": {k: 1000 * v / n for k, v in {"decode": decode, **times, **writers}.items()},
        "bootstrap_s": bootstrap,
        "fps_tracker": n / track_s,
        "fps_tracker_cpu_time": n / cpu_tracker,
        "fps_all_cpu_time": n / (cpu_decode + cpu_tracker + cpu_writers),
        "load_average_1min": os.getloadavg()[0],
        "fps_tracker_decode": n / (track_s + decode),
        "fps_with_txt": n / (track_s + decode + writers["txt"]),
        "fps_with_txt_overlay": n / (track_s + decode + writers["txt"] + writers["overlay"]),
        "tracks": len(lengths),
        "track_length_median": float(np.median(list(lengths.values()))) if lengths else 0.0,
        "tracks_over_25_frames": sum(1 for v in lengths.values() if v > 25),
        "longest_tracks": sorted(lengths.values(), reverse=True)[:10],
        "background_resets": background.resets,
        "background_realignments": background.realignments,
    }
    if baseline is not None:
        base_s = sum(baseline["times"].values())
        result["baseline"] = {
            "overrides": args.baseline_set,
            "ms_per_frame": {k: 1000 * v / n for k, v in baseline["times"].items()},
            "fps_tracker": n / base_s,
            "fps_tracker_cpu_time": n / baseline["cpu_s"],
            "tracks": len(baseline["lengths"]),
            "speed_ratio": base_s / track_s,
        }
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{args.video}: {n} frames {w}x{h}, background modelled at {background.model_size[1]}x{background.model_size[0]}")
    for key, value in result["ms_per_frame"].items():
        print(f"  {key:<11} {value:7.2f} ms/frame")
    print(f"  bootstrap   {bootstrap:7.2f} s once ({cfg.background.bootstrap_frames} frames)")
    print(f"frames/s: tracker {result['fps_tracker']:.0f} ({result['fps_tracker_cpu_time']:.0f} by CPU time; "
          f"load average {result['load_average_1min']:.1f}), + decode {result['fps_tracker_decode']:.0f}, "
          f"+ txt {result['fps_with_txt']:.0f}, + overlay video {result['fps_with_txt_overlay']:.0f} "
          f"({result['fps_all_cpu_time']:.0f} by CPU time)")
    print(f"tracks: {result['tracks']} (median length {result['track_length_median']:.0f} frames, "
          f"{result['tracks_over_25_frames']} longer than 25; longest {result['longest_tracks']}); "
          f"background restarts {background.resets}, realignments {background.realignments}")
    if baseline is not None:
        b = result["baseline"]
        print(f"baseline ({', '.join(args.baseline_set)}): tracker {b['fps_tracker']:.0f} frames/s "
              f"({b['fps_tracker_cpu_time']:.0f} by CPU time), {b['tracks']} tracks; this config runs at "
              f"{b['speed_ratio']:.2f}x the baseline's speed (same process)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
