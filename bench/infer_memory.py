"""Memory of streaming inference on the real video: peak RSS at 40, 150 and all 377 frames.

Runs ``infer.py`` logic (``segtrack.inference.track_source``, overlay video on) in a fresh
subprocess per measurement and reads the child's own peak resident set size
(``getrusage(RUSAGE_SELF).ru_maxrss``) after the run, and glibc's heap statistics (``mallinfo2``:
bytes of heap the process holds, and how many of them are free, i.e. fragmentation). One more
subprocess only loads the network (no frames): the baseline. Streaming means the peak does not
grow with the number of frames, so ``ratio = peak(longest) / peak(shortest)`` should be ~1.0
(within 1.10 is the goal), and the growth over the baseline the same at every length (one window
of frames plus the writers).

By default the network is a small untrained one (``--checkpoint`` takes a real one) and the
tracker keeps every detection (score threshold 0), so masks, tracks and the overlay are exercised
on every frame even without trained weights.

    .venv/bin/python bench/infer_memory.py [--json] [--checkpoint CKPT] [--video PATH]
        [--frames 40 150 377] [--min-size 96] [--max-size 192] [--window 8] [--threads 1]
        [--heap-policy mapped|glibc]

Needs ``../shared/data/videos/car-detection.mp4`` (or ``--video``). Prints numbers; asserts nothing.
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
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


def heap_mb() -> dict[str, float] | None:
    """glibc's ``mallinfo2``: heap held (``arena``), free inside it, and mmapped bytes, in MB."""
    name = ctypes.util.find_library("c")
    libc = ctypes.CDLL(name) if name else None
    if libc is None or not hasattr(libc, "mallinfo2"):
        return None

    class MallInfo2(ctypes.Structure):
        _fields_ = [(f, ctypes.c_size_t) for f in (
            "arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]

    libc.mallinfo2.restype = MallInfo2
    info = libc.mallinfo2()
    mb = 1.0 / (1024.0 * 1024.0)
    return {"heap_mb": info.arena * mb, "heap_free_mb": info.fordblks * mb, "mmapped_mb": info.hblkhd * mb}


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
    import segtrack.inference.runner as runner
    from segtrack.inference import OutputOptions, StreamOptions, track_source
    from segtrack.pipeline import LoadedNetwork
    from segtrack.models.checkpoint import load_network

    if args.heap_policy == "glibc":
        # The comparison run: glibc's own dynamic mmap threshold, as before the policy existed.
        runner.map_large_buffers = lambda *_args, **_kwargs: True

    result: dict = {"frames": args.child_frames}
    if args.child_frames == 0:
        load_network(args.checkpoint)
    else:
        summary = track_source(
            LoadedNetwork(*load_network(args.checkpoint)), args.video, OutputOptions(args.out),
            StreamOptions(window=args.window), TRACK_EVERYTHING, max_frames=args.child_frames, progress=False,
        )
        seq = next(iter(summary["sequences"].values()))
        result.update(frames_done=summary["frames"], fps=seq["fps"], network_fps=seq["network_fps"],
                      objects=seq["objects"], tracks=summary["tracks"])
    result["peak_rss_mb"] = peak_rss_mb()
    result["malloc_at_end"] = heap_mb()
    print(json.dumps(result))


def measure(args: argparse.Namespace, checkpoint: Path, frames: int, out: Path) -> dict:
    cmd = [
        sys.executable, str(Path(__file__).resolve()), "--child-frames", str(frames), "--checkpoint", str(checkpoint),
        "--video", str(args.video), "--out", str(out), "--window", str(args.window), "--threads", str(args.threads),
        "--heap-policy", args.heap_policy,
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
    parser.add_argument("--frames", type=int, nargs="+", default=[40, 150, 377], metavar="N",
                        help="run lengths to measure, shortest first (default 40 150 377)")
    parser.add_argument("--min-size", type=int, default=96, help="input size of the default network (shorter side)")
    parser.add_argument("--max-size", type=int, default=192)
    parser.add_argument("--window", type=int, default=8)
    parser.add_argument("--threads", type=int, default=1, help="torch threads in each run")
    parser.add_argument("--heap-policy", choices=("mapped", "glibc"), default="mapped",
                        help="mapped: segtrack's policy (frame-sized buffers mapped one by one, as track_source "
                             "sets it); glibc: the allocator's default, for the before/after comparison")
    parser.add_argument("--child-frames", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child_frames is not None:
        child(args)
        return 0
    if not args.video.is_file():
        print(f"infer_memory: video not found at {args.video} (pass --video)", file=sys.stderr)
        return 2
    if args.checkpoint is not None and not args.checkpoint.is_file():
        print(f"infer_memory: --checkpoint {args.checkpoint}: file not found", file=sys.stderr)
        return 2
    if any(n < 1 for n in args.frames) or args.frames != sorted(args.frames):
        print(f"infer_memory: --frames {args.frames}: expected positive lengths, shortest first", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="infer_memory.") as tmp:
        tmp_path = Path(tmp)
        checkpoint = args.checkpoint or make_checkpoint(tmp_path / "tiny.ckpt", args.min_size, args.max_size)
        baseline = measure(args, checkpoint, 0, tmp_path / "out0")
        runs = [measure(args, checkpoint, n, tmp_path / f"out{i + 1}") for i, n in enumerate(args.frames)]
    first, last = runs[0], runs[-1]
    report = {
        "video": str(args.video),
        "checkpoint": str(args.checkpoint) if args.checkpoint else f"untrained TINY, min_size {args.min_size}, max_size {args.max_size}",
        "window": args.window,
        "threads": args.threads,
        "heap_policy": args.heap_policy,
        "baseline_load_only": baseline,
        "runs": runs,
        "peak_rss_mb": {str(r["frames_done"]): r["peak_rss_mb"] for r in runs},
        "ratio_peak_longest_over_shortest": last["peak_rss_mb"] / first["peak_rss_mb"],
        "growth_over_baseline_mb": {str(r["frames_done"]): r["peak_rss_mb"] - baseline["peak_rss_mb"] for r in runs},
    }
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f"baseline (load network only): {baseline['peak_rss_mb']:.1f} MB peak RSS")
        for run in runs:
            heap = run["malloc_at_end"]
            held = f", heap {heap['heap_mb']:.0f} MB ({heap['heap_free_mb']:.0f} free) at the end" if heap else ""
            print(
                f"{run['frames_done']:4d} frames: {run['peak_rss_mb']:.1f} MB peak RSS "
                f"(+{run['peak_rss_mb'] - baseline['peak_rss_mb']:.1f} MB over baseline), {run['fps']:.2f} fps, "
                f"{run['objects']} objects written{held}"
            )
        print(f"ratio peak({last['frames_done']}) / peak({first['frames_done']}) = {report['ratio_peak_longest_over_shortest']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
