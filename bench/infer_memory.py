"""Memory of streaming inference on the real video: peak RSS at 100 frames and at all 377.

Runs ``infer.py`` logic (``segtrack.inference.track_source``, overlay video on) in a fresh
subprocess per measurement and reads the child's own peak resident set size
(``getrusage(RUSAGE_SELF).ru_maxrss``) after the run. A third subprocess only loads the network
(no frames): the baseline. Streaming means the peak does not grow with the number of frames, so
``ratio = peak(377) / peak(100)`` should be ~1.0, and the growth over the baseline should be the
same at 100 and 377 frames (one window of frames plus the writers).

By default the network is a small untrained one (``--checkpoint`` takes a real one) and the
tracker keeps every detection (score threshold 0), so masks, tracks and the overlay are exercised
on every frame even without trained weights.

    .venv/bin/python bench/infer_memory.py [--json] [--checkpoint CKPT] [--video PATH]
        [--frames 100 377] [--min-size 96] [--max-size 192] [--window 8] [--threads 1]

Needs ``../shared/data/videos/car-detection.mp4`` (or ``--video``). Prints numbers; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

DEFAULT_VIDEO = REPO.parent / "shared" / "data" / "videos" / "car-detection.mp4"

TRACK_EVERYTHING = {
    "classes": {
        "car": {"score_threshold": 0.0, "min_mask_area": 10, "max_embedding_distance": 1000.0, "keep_alive": 4},
        "pedestrian": {"score_threshold": 0.0, "min_mask_area": 10, "max_embedding_distance": 1000.0, "keep_alive": 6},
    }
}


def peak_rss_mb() -> float:
    # ru_maxrss is in KiB on Linux (bytes on macOS).
    scale = 1.0 / (1024.0 * 1024.0) if sys.platform == "darwin" else 1.0 / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * scale


def make_checkpoint(path: Path, min_size: int, max_size: int) -> Path:
    """A small untrained network in the segtrack checkpoint format."""
    import torch

    from segtrack.models import TINY, build_model
    from segtrack.training.checkpoint import MODEL_CONFIG_KEY, NET_PREFIX

    cfg = TINY.replace(min_size=min_size, max_size=max_size, detections_per_img=10)
    torch.manual_seed(0)
    net = build_model(cfg)
    state = {NET_PREFIX + k: v for k, v in net.state_dict().items()}
    torch.save({"state_dict": state, "hyper_parameters": {MODEL_CONFIG_KEY: cfg.to_dict()}}, path)
    return path


def child(args: argparse.Namespace) -> None:
    """Run in the subprocess: inference on ``--child-frames`` frames (0 = load only), print JSON."""
    import torch

    torch.set_num_threads(args.threads)
    from segtrack.inference import track_source
    from segtrack.training.checkpoint import load_network

    result: dict = {"frames": args.child_frames}
    if args.child_frames == 0:
        load_network(args.checkpoint)
    else:
        summary = track_source(
            args.checkpoint, args.video, args.out, tracker_config=TRACK_EVERYTHING, window=args.window,
            max_frames=args.child_frames, progress=False,
        )
        seq = next(iter(summary["sequences"].values()))
        result.update(frames_done=summary["frames"], fps=seq["fps"], network_fps=seq["network_fps"],
                      objects=seq["objects"], tracks=summary["tracks"])
    result["peak_rss_mb"] = peak_rss_mb()
    print(json.dumps(result))


def measure(args: argparse.Namespace, checkpoint: Path, frames: int, out: Path) -> dict:
    cmd = [
        sys.executable, str(Path(__file__).resolve()), "--child-frames", str(frames), "--checkpoint", str(checkpoint),
        "--video", str(args.video), "--out", str(out), "--window", str(args.window), "--threads", str(args.threads),
    ]
    env = {**os.environ, "OMP_NUM_THREADS": str(args.threads)}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=3600)
    if proc.returncode != 0:
        raise SystemExit(f"infer_memory: child run on {frames} frames failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--checkpoint", type=Path, default=None, help="segtrack checkpoint (default: a small untrained one)")
    parser.add_argument("--video", type=Path, default=DEFAULT_VIDEO)
    parser.add_argument("--frames", type=int, nargs=2, default=[100, 377], metavar=("SHORT", "LONG"))
    parser.add_argument("--min-size", type=int, default=96, help="input size of the default network (shorter side)")
    parser.add_argument("--max-size", type=int, default=192)
    parser.add_argument("--window", type=int, default=8)
    parser.add_argument("--threads", type=int, default=1, help="torch threads in each run")
    parser.add_argument("--child-frames", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child_frames is not None:
        child(args)
        return 0
    if not args.video.is_file():
        print(f"infer_memory: video not found at {args.video} (pass --video)", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="infer_memory.") as tmp:
        tmp_path = Path(tmp)
        checkpoint = args.checkpoint or make_checkpoint(tmp_path / "tiny.ckpt", args.min_size, args.max_size)
        baseline = measure(args, checkpoint, 0, tmp_path / "out0")
        short = measure(args, checkpoint, args.frames[0], tmp_path / "out1")
        long = measure(args, checkpoint, args.frames[1], tmp_path / "out2")
    report = {
        "video": str(args.video),
        "checkpoint": str(args.checkpoint) if args.checkpoint else f"untrained TINY, min_size {args.min_size}, max_size {args.max_size}",
        "window": args.window,
        "baseline_load_only": baseline,
        "short": short,
        "long": long,
        "ratio_peak_long_over_short": long["peak_rss_mb"] / short["peak_rss_mb"],
        "growth_over_baseline_mb": {
            str(short["frames_done"]): short["peak_rss_mb"] - baseline["peak_rss_mb"],
            str(long["frames_done"]): long["peak_rss_mb"] - baseline["peak_rss_mb"],
        },
    }
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f"baseline (load network only): {baseline['peak_rss_mb']:.1f} MB peak RSS")
        for run in (short, long):
            print(
                f"{run['frames_done']:4d} frames: {run['peak_rss_mb']:.1f} MB peak RSS "
                f"(+{run['peak_rss_mb'] - baseline['peak_rss_mb']:.1f} MB over baseline), {run['fps']:.2f} fps, "
                f"{run['objects']} objects written"
            )
        print(f"ratio peak({long['frames_done']}) / peak({short['frames_done']}) = {report['ratio_peak_long_over_short']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
