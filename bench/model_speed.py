"""Per-frame forward time of the nine Table-3 configurations, as ratios to configuration 1 (Track R-CNN).

All configurations are measured in one run, on the same input, interleaved rep by rep (so a
change of machine load hits every configuration alike), in eval mode with a fixed workload:
exactly `--rois` proposals and `--detections` detections per frame (`SegTrackNet.fix_workload`),
because with untrained weights the scores would otherwise decide how much work the heads do.
Also measured: the cost of PONO alone (backbone up to conv4 of cfg2 vs cfg3, which differ only
in PONO).

    python bench/model_speed.py                 # table (a few minutes on 2 CPU cores)
    python bench/model_speed.py --json          # {"input": [T, H, W], "rois": N, "configs": ..., "ratio_to_cfg1": ...}
    python bench/model_speed.py --device cuda --height 375 --width 1242 --window 8 --rois 300

The paper reports FPS on a GPU at KITTI resolution; ratios measured on a CPU at a small input
weight the RoI heads (conv5 per RoI) differently, so read them as "this machine, this size".

End to end (``end_to_end_ms_per_frame`` per configuration of ``--e2e-configs``, default cfg1 and
cfg9, and ``end_to_end_speedup_cfg9_over_cfg1``): what ``segtrack track`` pays per frame of a
video, as ``bench/stage_profile.py`` measures it (its per-stage table is in the JSON under
``end_to_end``): frames of the real video decoded and resized to ``--e2e-height`` x
``--e2e-width`` (375x1242), windows of ``--e2e-window`` frames streamed with each configuration's
shipped overlap (``pipeline.default_keep``: the network cost of a window is divided by the frames
it emits), the network with the shipped test-time workload fixed (``rpn_post_nms_top_n_test``
proposals and ``detections_per_img`` detections per frame, 1,000 and 100 for every Table-3
configuration), masks pasted and resized to the video's size, the tracker keeping every
detection, the txt and overlay-video writers. ``--e2e-configs none`` skips it; ``--no-table``
skips the nine-configuration table and the PONO part.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Callable

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from segtrack.models import TABLE3_CONFIGS, build_model  # noqa: E402
from segtrack.pipeline import DEFAULT_WINDOW  # noqa: E402

DEFAULT_VIDEO = Path(__file__).resolve().parents[2] / "shared" / "data" / "videos" / "car-detection.mp4"


def _timer(device: torch.device) -> Callable[[], float]:
    def now() -> float:
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        return time.perf_counter()

    return now


def measure(args: argparse.Namespace) -> dict:
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit("model_speed: --device cuda but CUDA is not available")
    torch.manual_seed(0)
    names = [n for n in TABLE3_CONFIGS if n in args.configs]
    if "cfg1" not in names:
        raise SystemExit("model_speed: cfg1 (the baseline of every ratio) must be among --configs")
    models = {}
    for name in names:
        model = build_model(TABLE3_CONFIGS[name]).to(device).eval()
        model.fix_workload(args.rois, args.detections)
        models[name] = model
    images = torch.rand(args.window, 3, args.height, args.width, device=device)
    now = _timer(device)
    times: dict[str, list[float]] = {n: [] for n in names}
    with torch.inference_mode():
        for name in names:  # warm-up: allocator, kernels, lazy init
            for _ in range(args.warmup):
                models[name](images)
        for _ in range(args.reps):
            for name in names:
                start = now()
                _, dets = models[name](images)
                times[name].append(now() - start)
                got = [d["boxes"].shape[0] for d in dets]
                if any(g != args.detections for g in got):
                    raise SystemExit(f"model_speed: {name} produced {got} detections, expected {args.detections}")

        pono: dict[str, float] = {}
        if "cfg2" in models and "cfg3" in models:
            normalised = models["cfg2"].transform(images)[0].tensors
            back = {"plain": models["cfg2"].backbone, "pono": models["cfg3"].backbone}
            samples: dict[str, list[float]] = {k: [] for k in back}
            for key, module in back.items():
                module(normalised)
            for _ in range(max(args.reps, 3)):
                for key, module in back.items():
                    start = now()
                    module(normalised)
                    samples[key].append(now() - start)
            plain = min(samples["plain"]) * 1000 / args.window
            with_pono = min(samples["pono"]) * 1000 / args.window
            pono = {
                "backbone_ms_per_frame_plain": round(plain, 3),
                "backbone_ms_per_frame_pono": round(with_pono, 3),
                "overhead_ratio": round(with_pono / plain, 4),
            }

    # the minimum over reps: on a shared machine, load only ever adds time
    ms = {n: min(times[n]) * 1000 / args.window for n in names}
    result = {
        "input": [args.window, args.height, args.width],
        "rois": args.rois,
        "detections": args.detections,
        "device": str(device),
        "reps": args.reps,
        "configs": {n: {"ms_per_frame": round(ms[n], 3)} for n in names},
        "ratio_to_cfg1": {n: round(ms["cfg1"] / ms[n], 4) for n in names if n != "cfg1"},
    }
    if pono:
        result["pono"] = pono
    return result


def end_to_end(args: argparse.Namespace) -> dict:
    """``end_to_end_ms_per_frame`` of ``args.e2e_configs`` and the cfg9 / cfg1 speed-up (module docstring)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import stage_profile

    names = [n for n in TABLE3_CONFIGS if n in args.e2e_configs]
    shipped = {n: (TABLE3_CONFIGS[n].rpn_post_nms_top_n_test, TABLE3_CONFIGS[n].detections_per_img) for n in names}
    rois, detections = args.e2e_rois, args.e2e_detections
    if rois is None or detections is None:
        if len(set(shipped.values())) > 1:
            raise SystemExit(f"model_speed: the configurations ship different workloads {shipped}; "
                             "give --e2e-rois and --e2e-detections")
        rois = rois if rois is not None else next(iter(shipped.values()))[0]
        detections = detections if detections is not None else next(iter(shipped.values()))[1]
    if detections > 2 * rois:
        raise SystemExit(f"model_speed: {detections} detections cannot come from {rois} RoIs (two classes per RoI)")
    profile_args = argparse.Namespace(
        config=names, height=args.e2e_height, width=args.e2e_width, window=args.e2e_window, rois=rois,
        detections=detections, reps=args.e2e_reps, warmup=args.e2e_warmup, device=args.device, half=False,
        video=args.video, score_floor=0.0,
    )
    profile = stage_profile.measure(profile_args)
    totals = profile["total_ms_per_frame"]
    out: dict = {"end_to_end_ms_per_frame": {n: round(totals[n], 1) for n in names}, "end_to_end": profile}
    if "cfg1" in totals and "cfg9" in totals:
        out["end_to_end_speedup_cfg9_over_cfg1"] = round(totals["cfg1"] / totals["cfg9"], 3)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--window", type=int, default=4, help="frames per forward (T)")
    parser.add_argument("--height", type=int, default=192)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--rois", type=int, default=32, help="proposals per frame (fixed)")
    parser.add_argument("--detections", type=int, default=16, help="detections per frame (fixed)")
    parser.add_argument("--reps", type=int, default=2, help="timed forwards per configuration")
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--configs", nargs="+", default=list(TABLE3_CONFIGS), help="subset of cfg1..cfg9")
    parser.add_argument("--json", action="store_true", help="print the result as JSON only")
    parser.add_argument(
        "--no-export", action="store_true", help="skip the scripted-vs-eager and end-to-end fps part (bench/export_speed.py)"
    )
    parser.add_argument("--no-table", action="store_true", help="skip the nine-configuration table and the PONO part")
    parser.add_argument("--e2e-configs", nargs="+", default=["cfg1", "cfg9"], metavar="CFG",
                        help="configurations measured end to end (default cfg1 cfg9; 'none' skips)")
    parser.add_argument("--e2e-height", type=int, default=375)
    parser.add_argument("--e2e-width", type=int, default=1242)
    parser.add_argument("--e2e-window", type=int, default=DEFAULT_WINDOW, help=f"frames per window (default {DEFAULT_WINDOW}, as shipped)")
    parser.add_argument("--e2e-rois", type=int, default=None, help="proposals per frame (default: the configs' rpn_post_nms_top_n_test)")
    parser.add_argument("--e2e-detections", type=int, default=None, help="detections per frame (default: the configs' detections_per_img)")
    parser.add_argument("--e2e-reps", type=int, default=1, help="timed windows per configuration (end to end)")
    parser.add_argument("--e2e-warmup", type=int, default=0, help="untimed windows per configuration first (end to end)")
    parser.add_argument("--video", type=Path, default=DEFAULT_VIDEO, help="video the end-to-end part decodes")
    args = parser.parse_args(argv)
    args.e2e_configs = [] if args.e2e_configs == ["none"] else args.e2e_configs
    unknown = sorted(set(args.e2e_configs) - set(TABLE3_CONFIGS))
    if unknown:
        parser.error(f"--e2e-configs: unknown configurations {unknown}; choose from {list(TABLE3_CONFIGS)} or none")
    for name in ("e2e_height", "e2e_width", "e2e_window", "e2e_reps"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.e2e_warmup < 0:
        parser.error(f"--e2e-warmup must be >= 0, got {args.e2e_warmup}")
    if args.e2e_configs and not args.video.is_file():
        parser.error(f"--video {args.video}: file not found (the end-to-end part decodes it; --e2e-configs none skips it)")
    for name in ("window", "height", "width", "rois", "detections", "reps"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1")
    if args.detections > 2 * args.rois:
        parser.error("--detections cannot exceed 2 x --rois (two classes per RoI)")
    unknown = sorted(set(args.configs) - set(TABLE3_CONFIGS))
    if unknown:
        parser.error(f"unknown configurations {unknown}; choose from {list(TABLE3_CONFIGS)}")
    result = measure(args) if not args.no_table else {"device": args.device}
    if args.e2e_configs:
        result.update(end_to_end(args))
    if not args.no_export:
        # The exported-model numbers live in export_speed.py; merged here so one
        # command gives the whole picture, including on a GPU with --device cuda.
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from export_speed import export_results

        result.update(export_results(device=args.device))
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    if "configs" in result:
        t, h, w = result["input"]
        print(f"input {t}x{h}x{w}, {result['rois']} RoIs and {result['detections']} detections per frame, {result['device']}")
        print(f"{'cfg':<6}{'ms/frame':>12}{'cfg1 / cfg':>12}")
        for name, entry in result["configs"].items():
            ratio = 1.0 if name == "cfg1" else result["ratio_to_cfg1"][name]
            print(f"{name:<6}{entry['ms_per_frame']:>12.1f}{ratio:>12.2f}")
    if "pono" in result:
        p = result["pono"]
        print(
            f"PONO alone (ResNet-50 to conv4): {p['backbone_ms_per_frame_plain']:.1f} -> "
            f"{p['backbone_ms_per_frame_pono']:.1f} ms/frame (x{p['overhead_ratio']:.3f})"
        )
    if "end_to_end_ms_per_frame" in result:
        e2e = result["end_to_end"]
        t, h, w = e2e["input"]
        keeps = ", ".join(f"{n} keep {v['keep']}" for n, v in e2e["windows"].items())
        print(f"end to end at {h}x{w}, windows of {t} ({keeps}), {e2e['rois']} RoIs / {e2e['detections']} detections per frame:")
        for name, ms_frame in result["end_to_end_ms_per_frame"].items():
            print(f"  {name}: {ms_frame:.0f} ms/frame")
        if "end_to_end_speedup_cfg9_over_cfg1" in result:
            print(f"  cfg9 speed-up over cfg1: x{result['end_to_end_speedup_cfg9_over_cfg1']:.2f}")
    if "scripted_over_eager" in result:
        fps = result["end_to_end_fps"]
        print(f"scripted / eager time: {result['scripted_over_eager']:.3f}")
        print(f"end-to-end fps (decode + network + tracker + writing): full {fps['full']:.3f}, half {fps['half']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
