"""Frames/s of the TorchScript tracker (scripted, saved, loaded) vs segtrack.tracking.Tracker.

Both get the same oracle detections (bench/oracle_tracking.py: real KITTI MOTS val ground truth
with noise) in one process; only the tracker calls are timed (decoding is the detector's cost).
The scripted tracker's ``forward`` takes ``bool [N, H, W]`` frame masks (and returns frame
masks), the NumPy one crops, as each is fed in deployment; ``ScriptedTracker.forward_crops`` is
timed too (crops in and out, as the NumPy tracker). Each tracker runs ``--repeats`` times over the sequence (reset between); the
first scripted pass includes TorchScript's profiling warm-up and is reported apart.

    python bench/scripted_tracker_speed.py                      # 0014, 60 frames, noise 0.5
    python bench/scripted_tracker_speed.py --sequence 0016 --frames 100 --option kalman
    python bench/scripted_tracker_speed.py --baseline-path /tmp/old --baseline old.scripted_tracker

``--baseline`` names a module (found on ``--baseline-path``) with another ``ScriptedTracker``, for
instance an earlier version copied out of the repository; it is timed in the same passes.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import sys
import tempfile
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

import oracle_tracking  # noqa: E402
from segtrack.data import read_mots_txt  # noqa: E402
from segtrack.deploy.scripted_tracker import ScriptedTracker  # noqa: E402
from segtrack.tracking import Tracker, TrackerConfig  # noqa: E402

OPTIONS = {
    "default": lambda c: c,
    "kalman": lambda c: dataclasses.replace(c, kalman=True, motion_weight=0.2),
    "mask-iou": lambda c: dataclasses.replace(c, mask_iou_weight=0.3),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=oracle_tracking.DEFAULT_DATA)
    parser.add_argument("--sequence", default="0014")
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--noise", type=float, default=0.5)
    parser.add_argument("--option", choices=sorted(OPTIONS), default="default")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--clock", choices=sorted(oracle_tracking.CLOCKS), default="wall", help="wall or process CPU time")
    parser.add_argument("--freeze", action="store_true", help="also time torch.jit.freeze of the loaded module")
    parser.add_argument("--baseline", help="module with another ScriptedTracker to time in the same run")
    parser.add_argument("--baseline-path", type=Path, help="directory to import --baseline from")
    args = parser.parse_args(argv)
    if args.frames < 1 or args.repeats < 1:
        parser.error("--frames and --repeats must be >= 1")
    path = args.data / "instances_txt" / f"{args.sequence}.txt"
    if not path.is_file():
        parser.error(f"--sequence {args.sequence}: {path} not found")
    torch.set_num_threads(args.threads)
    contenders = {"ScriptedTracker (loaded)": ScriptedTracker}
    if args.baseline:
        if args.baseline_path is not None:
            if not args.baseline_path.is_dir():
                parser.error(f"--baseline-path {args.baseline_path}: not a directory")
            sys.path.insert(0, str(args.baseline_path))
        try:
            contenders[f"baseline {args.baseline}"] = importlib.import_module(args.baseline).ScriptedTracker
        except (ImportError, AttributeError) as error:
            parser.error(f"--baseline {args.baseline}: cannot import a ScriptedTracker from it ({error})")

    gt = read_mots_txt(path, name=args.sequence)
    height, width = gt.image_size
    noise = oracle_tracking.Noise(0.1, 0.5, 0.7, 1.0).scaled(args.noise)
    frames = [f.decode(height, width) for f in oracle_tracking.make_oracle_detections(gt, args.frames, noise, seed=0)]
    inputs = [
        tuple(torch.from_numpy(a) for a in (d.boxes, d.labels, d.scores, d.masks, d.embeddings)) for d in frames
    ]
    crop_inputs = [
        (
            torch.from_numpy(d.boxes), torch.from_numpy(d.labels), torch.from_numpy(d.scores),
            [torch.from_numpy(c.crop) for c in d.crops],
            torch.tensor([[c.x, c.y] for c in d.crops], dtype=torch.int64).reshape(-1, 2),
            height, width, torch.from_numpy(d.embeddings),
        )
        for d in frames
    ]
    config = OPTIONS[args.option](TrackerConfig())
    scripted = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, cls in contenders.items():
            saved = Path(tmp) / "tracker.pt"
            torch.jit.save(torch.jit.script(cls(config)), str(saved))
            scripted[name] = torch.jit.load(str(saved))
            if hasattr(scripted[name], "forward_crops"):
                scripted[f"{name.split(' (')[0]}.forward_crops"] = scripted[name]
                if args.freeze:
                    frozen = torch.jit.freeze(scripted[name].eval(), preserved_attrs=["forward_crops", "reset"])
                    scripted["frozen (loaded)"] = frozen
                    scripted["frozen.forward_crops"] = frozen

    clock = oracle_tracking.CLOCKS[args.clock]
    python_s: list[float] = []
    scripted_s: dict[str, list[float]] = {name: [] for name in scripted}
    for _ in range(args.repeats):
        tracker = Tracker(config)
        start = clock()
        for d in frames:
            tracker.update(d)
        python_s.append(clock() - start)
        for name, module in scripted.items():
            module.reset()
            if name.endswith(".forward_crops"):
                start = clock()
                for c in crop_inputs:
                    module.forward_crops(*c)
            else:
                start = clock()
                for x in inputs:
                    module(*x)
            scripted_s[name].append(clock() - start)
    n = len(frames)
    py_fps = n / min(python_s)
    print(f"sequence {args.sequence}, {n} frames, noise {args.noise}, option {args.option}, threads {args.threads}, clock {args.clock}")
    print(f"python Tracker            {py_fps:8.1f} frames/s (best of {args.repeats})")
    for name, seconds in scripted_s.items():
        warm = seconds[1:] if len(seconds) > 1 else seconds
        fps = n / min(warm)
        print(f"{name:<26}{fps:8.1f} frames/s (best warm pass; first pass {n / seconds[0]:.1f}), ratio to python {fps / py_fps:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
