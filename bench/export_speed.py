"""Speed of the exported TorchScript model: scripted vs eager, and end-to-end frames per second.

1. ``scripted_over_eager``: time of one window through the exported module (``torch.jit.script``
   of :class:`segtrack.deploy.DeployedSegTrack`, uint8 frames in) over the time of the eager
   ``SegTrackNet.stream`` on the same frames (uint8 -> float conversion included in both), median
   of ``--repeats`` alternating calls after warm-up (TorchScript's profiling executor optimises
   on the first calls of each input shape; a deployment pays that once). < 1 = the export is faster.
   Beside them, on the CPU, the ``.pt2`` export (``segtrack.deploy.exported_program``: the dense
   part as a ``torch.export`` ExportedProgram, the value-dependent tail in TorchScript), in the
   same alternation: ``exported_over_eager``, ``exported_over_scripted``, and frames per second of
   all three (``fps``).
2. ``end_to_end_fps``: the standalone runner's loop (decode + network + tracker + writing the
   ``<seq>.txt`` and the overlay video), frames per second from its ``summary.json``, with the
   exported module at KITTI size (375x1242, ``full``) and half of it (188x621, ``half``). The
   source is a video of exactly that size (frames of ``../shared/data/videos/car-detection.mp4``
   resized, else a synthetic one) written before timing.
3. ``one_file_over_python_fps`` (CPU): the network + tracker file (``segtrack export
   --with-tracker``, driven as ``python -m segtrack.deploy.run_tracked`` drives it) over the Python
   runner (``segtrack track``'s path: eager network, NumPy tracker), frames per second of whole
   passes over the same clip of the real video (``--tracked-frames`` frames at
   ``--tracked-size``, PNG frames), alternating after two warm-up passes each; > 1 = the file is
   faster. ``same_txt`` says whether the two wrote the same ``<seq>.txt``.

The network is the default configuration (``--config cfg9``: ResNet-50+PONO, Bi-ConvLSTM, vectors
from the mask) with untrained weights, so its work is fixed with ``SegTrackNet.fix_workload``
(``--rois`` proposals and ``--detections`` detections per frame, no NMS/score pruning) and the
tracker keeps every detection. Ratios compare runs in this process only; no absolute time is
asserted anywhere.

    .venv/bin/python bench/export_speed.py [--json] [--device cpu|cuda] [--half] [--config cfg9]
        [--ratio-size 188x621] [--ratio-window 2] [--window 4] [--frames 6] [--rois 100]
        [--detections 20] [--repeats 3] [--no-end-to-end] [--no-exported-program] [--no-tracked]
        [--tracked-size 96x320] [--tracked-frames 8]

``--half`` (CUDA only) exports float16 for the end-to-end runs. On a GPU use e.g. ``--device cuda
--window 8 --frames 64 --rois 300``.

For ``bench/model_speed.py``: ``from export_speed import export_results`` (this folder on
``sys.path``) and ``out.update(export_results(device=args.device))`` adds
``"scripted_over_eager"`` and ``"end_to_end_fps": {"full": .., "half": ..}``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

DEFAULT_VIDEO = REPO.parent / "shared" / "data" / "videos" / "car-detection.mp4"
KITTI_SIZE = (375, 1242)
HALF_SIZE = (188, 621)

TRACK_EVERYTHING = {
    "classes": {
        "car": {"score_threshold": 0.0, "min_mask_area": 10, "max_embedding_distance": 1000.0, "keep_alive": 4},
        "pedestrian": {"score_threshold": 0.0, "min_mask_area": 10, "max_embedding_distance": 1000.0, "keep_alive": 6},
    }
}


def build_network(config: str, num_rois: int, num_detections: int, device: str) -> tuple[torch.nn.Module, Any]:
    """An untrained network of a Table-3 configuration with a fixed workload (see module docstring)."""
    from segtrack.models import TABLE3_CONFIGS, build_model

    if config not in TABLE3_CONFIGS:
        raise SystemExit(f"--config {config!r}: expected one of {sorted(TABLE3_CONFIGS)}")
    cfg = TABLE3_CONFIGS[config]
    torch.manual_seed(0)
    net = build_model(cfg).eval()
    net.fix_workload(num_rois, num_detections)
    return net.to(device), cfg


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def scripted_over_eager(
    config: str = "cfg9",
    size: tuple[int, int] = HALF_SIZE,
    window: int = 2,
    repeats: int = 3,
    device: str = "cpu",
    num_rois: int = 100,
    num_detections: int = 20,
    exported_program: bool = True,
) -> dict[str, Any]:
    """Median seconds per window of the exported module, of eager ``stream`` and (CPU, unless
    ``exported_program=False``) of the ``.pt2`` export; their ratios and frames per second."""
    from segtrack.deploy import DeployedSegTrack
    from segtrack.deploy.load import quiet_jit_deprecation

    net, cfg = build_network(config, num_rois, num_detections, device)
    with quiet_jit_deprecation():
        scripted = torch.jit.script(DeployedSegTrack(net, window))
    frames = torch.from_numpy(np.random.default_rng(0).integers(0, 256, (window, 3, *size), dtype=np.uint8))
    frames = frames.to(device)
    keep = max(1, window // 2)
    program = _load_program(net, cfg, size, window, keep) if exported_program and device == "cpu" else None

    def eager_call() -> None:
        net.stream(frames.float().div(255.0), [], keep)

    def scripted_call() -> None:
        scripted(frames, [], keep)

    def program_call() -> None:
        program.stream(frames, [], keep)

    variants = [("eager", eager_call), ("scripted", scripted_call)]
    if program is not None:
        variants.append(("exported", program_call))
    times: dict[str, list[float]] = {name: [] for name, _ in variants}
    with torch.inference_mode():
        eager_call()
        for _ in range(3):  # the profiling executor specialises and optimises over the first calls
            scripted_call()
            if program is not None:
                program_call()  # its tail is TorchScript too
        for _ in range(repeats):
            for name, call in variants:  # alternating: a load change hits every variant alike
                _sync(device)
                t0 = time.perf_counter()
                call()
                _sync(device)
                times[name].append(time.perf_counter() - t0)
    median = {name: statistics.median(values) for name, values in times.items()}
    out: dict[str, Any] = {
        "config": config, "size": list(size), "window": window, "device": device,
        "eager_s": median["eager"], "scripted_s": median["scripted"], "ratio": median["scripted"] / median["eager"],
        "fps": {name: window / value for name, value in median.items()},
    }
    if program is not None:
        out["exported_s"] = median["exported"]
        out["exported_over_eager"] = median["exported"] / median["eager"]
        out["exported_over_scripted"] = median["exported"] / median["scripted"]
    else:
        out["exported_skipped"] = "the .pt2 export runs on the CPU only (segtrack.deploy.exported_program)"
    return out


def _load_program(net: torch.nn.Module, cfg: Any, size: tuple[int, int], window: int, keep: int) -> Any:
    """The network as a ``.pt2`` (torch.export of the dense part + TorchScript tail), written and loaded back."""
    from segtrack.deploy.exported_program import ProgramOptions, export_network_program, load_exported_program

    with tempfile.TemporaryDirectory(prefix="export_speed.") as tmp:
        path = Path(tmp) / "model.pt2"
        export_network_program(net, cfg, path, ProgramOptions(window=window, height=size[0], width=size[1], keep=keep,
                                                              verify=False))
        return load_exported_program(path)[0]


def write_source_video(path: Path, size: tuple[int, int], frames: int, video: Path | None) -> Path:
    """``frames`` frames of ``video`` (or synthetic ones) resized to ``size``, MJPG."""
    h, w = size
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (w, h))
    if not writer.isOpened():
        raise SystemExit(f"cannot write {path} (OpenCV MJPG writer)")
    cap = cv2.VideoCapture(str(video)) if video is not None and video.is_file() else None
    rng = np.random.default_rng(0)
    for i in range(frames):
        ok, img = cap.read() if cap is not None else (False, None)
        if not ok:
            img = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
            img[h // 3 : h // 2, (7 * i) % w : (7 * i) % w + w // 8] = 230
        writer.write(cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA))
    writer.release()
    if cap is not None:
        cap.release()
    return path


def end_to_end_fps(
    config: str = "cfg9",
    sizes: dict[str, tuple[int, int]] | None = None,
    frames: int = 6,
    window: int = 4,
    device: str = "cpu",
    half: bool = False,
    num_rois: int = 100,
    num_detections: int = 20,
    video: Path | None = DEFAULT_VIDEO,
) -> dict[str, Any]:
    """Frames per second of the standalone runner at each size (``{"full": fps, "half": fps}`` by default)."""
    from segtrack.deploy import ExportOptions, export_network, load_exported
    from segtrack.deploy.run_exported import run_module
    from segtrack.inference import OutputOptions, StreamOptions
    from segtrack.inference import plan_windows

    sizes = sizes or {"full": KITTI_SIZE, "half": HALF_SIZE}
    net, cfg = build_network(config, num_rois, num_detections, "cpu")
    fps: dict[str, float] = {}
    details: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="export_speed.") as tmp:
        for name, (h, w) in sizes.items():
            folder = Path(tmp) / name
            model = folder / "model.pt"
            export_network(net, cfg, model, ExportOptions(window=window, height=h, width=w, half=half, device=device,
                                                          verify=False), TRACK_EVERYTHING)
            source = write_source_video(folder / "clip.avi", (h, w), frames, video)
            module, meta = load_exported(model, device=device)
            # Warm-up outside the timing: every window shape the run will see, twice.
            plans = plan_windows(frames, window, meta["keep"], meta["offset"])
            with torch.inference_mode():
                for length, keep in sorted({(p.length, p.keep) for p in plans}):
                    for _ in range(2):
                        module(torch.zeros(length, 3, h, w, dtype=torch.uint8, device=device), [], keep)
            summary = run_module(module, meta, str(source), OutputOptions(folder / "out"), StreamOptions(device=device),
                                 progress=False)
            fps[name] = float(summary["fps"])
            seq = summary["sequences"]["clip"]
            details[name] = {"size": [h, w], "frames": summary["frames"], "fps": fps[name],
                             "network_fps": seq["network_fps"], "objects": seq["objects"]}
    return {"fps": fps, "details": details, "window": window, "keep": meta["keep"], "half": half}


def write_clip_folder(folder: Path, size: tuple[int, int], frames: int, video: Path) -> Path:
    """The first ``frames`` frames of ``video`` resized to ``size`` (h, w) with INTER_AREA, as 000000.png ..."""
    if not video.is_file():
        raise SystemExit(f"{video}: the real video is needed for the tracked-file comparison (--no-tracked skips it)")
    folder.mkdir(parents=True)
    capture = cv2.VideoCapture(str(video))
    for i in range(frames):
        ok, image = capture.read()
        if not ok:
            raise SystemExit(f"{video}: only {i} frames, {frames} asked")
        cv2.imwrite(str(folder / f"{i:06d}.png"), cv2.resize(image, (size[1], size[0]), interpolation=cv2.INTER_AREA))
    capture.release()
    return folder


def tracked_over_python(
    config: str = "cfg9",
    size: tuple[int, int] = (96, 320),
    frames: int = 8,
    window: int = 4,
    repeats: int = 3,
    num_rois: int = 100,
    num_detections: int = 20,
    video: Path = DEFAULT_VIDEO,
) -> dict[str, Any]:
    """The one-file runner (``segtrack export --with-tracker``: network + tracker in TorchScript,
    driven as ``segtrack.deploy.run_tracked`` does: decode, push each frame, RLE lines) against the
    Python runner (``segtrack track``'s path: :func:`segtrack.inference.track_source` with the
    eager network and the NumPy tracker, ``<seq>.txt`` only) on the same clip of the real video,
    CPU. Each is warmed up by two passes, then ``repeats`` alternating timed passes; medians of the
    wall time of a whole pass. Also says whether the two ``<seq>.txt`` are byte-equal."""
    from segtrack.deploy import ExportOptions, export_network
    from segtrack.deploy.run_tracked import frame_files, load_tracked, mots_lines, track_frames
    from segtrack.inference import OutputOptions, StreamOptions, track_source
    from segtrack.pipeline import LoadedNetwork

    net, cfg = build_network(config, num_rois, num_detections, "cpu")
    with tempfile.TemporaryDirectory(prefix="export_speed.") as tmp:
        clip = write_clip_folder(Path(tmp) / "clip", size, frames, video)
        model = Path(tmp) / "tracked.pt"
        export_network(net, cfg, model, ExportOptions(window=window, height=size[0], width=size[1], with_tracker=True,
                                                      verify=False), TRACK_EVERYTHING)
        module, _ = load_tracked(str(model))
        files = frame_files(clip)

        def one_file() -> str:
            lines: list[str] = []
            for index, result in track_frames(module, files):
                lines.extend(mots_lines(index, result))
            return "".join(line + "\n" for line in lines)

        run = {"n": 0}

        def python_runner() -> str:
            run["n"] += 1
            out = Path(tmp) / f"python{run['n']}"
            track_source(LoadedNetwork(net, cfg), str(clip), OutputOptions(out, video=False),
                         StreamOptions(window=window), TRACK_EVERYTHING, progress=False)
            return (out / "clip.txt").read_text()

        seconds: dict[str, list[float]] = {"one_file": [], "python": []}
        # Warm-up: TorchScript's profiling executor profiles the first calls of each window shape
        # and optimises on a later one; two passes let both runners reach their steady state.
        texts = {}
        for _ in range(2):
            texts = {"one_file": one_file(), "python": python_runner()}
        for _ in range(repeats):
            for name, call in (("python", python_runner), ("one_file", one_file)):
                t0 = time.perf_counter()
                texts[name] = call()
                seconds[name].append(time.perf_counter() - t0)
    median = {name: statistics.median(values) for name, values in seconds.items()}
    return {
        "config": config, "size": list(size), "frames": frames, "window": window, "repeats": repeats,
        "seconds": median, "fps": {name: frames / value for name, value in median.items()},
        "one_file_over_python_fps": median["python"] / median["one_file"],
        "same_txt": texts["one_file"] == texts["python"], "objects": texts["python"].count("\n"),
    }


def export_results(
    device: str = "cpu",
    config: str = "cfg9",
    half: bool = False,
    ratio_size: tuple[int, int] = HALF_SIZE,
    ratio_window: int = 2,
    window: int = 4,
    frames: int = 6,
    num_rois: int = 100,
    num_detections: int = 20,
    repeats: int = 3,
    end_to_end: bool = True,
    exported_program: bool = True,
    tracked: bool = True,
    tracked_size: tuple[int, int] = (96, 320),
    tracked_frames: int = 8,
) -> dict[str, Any]:
    """``{"scripted_over_eager": ratio, "exported_over_eager", "exported_over_scripted" (CPU),
    "end_to_end_fps": {"full", "half"}, "one_file_over_python_fps" (CPU), "export_details": {...}}``."""
    ratio = scripted_over_eager(config, ratio_size, ratio_window, repeats, device, num_rois, num_detections,
                                exported_program)
    exported = {key: ratio[key] for key in ("exported_over_eager", "exported_over_scripted") if key in ratio}
    e2e = end_to_end_fps(config, None, frames, window, device, half, num_rois, num_detections) if end_to_end else {
        "fps": {}, "details": {}, "skipped": "--no-end-to-end"}
    one_file = tracked_over_python(config, tracked_size, tracked_frames, window, repeats, num_rois, num_detections) \
        if tracked and device == "cpu" else None
    if one_file is not None:
        exported["one_file_over_python_fps"] = one_file["one_file_over_python_fps"]
    return {
        "scripted_over_eager": ratio["ratio"],
        **exported,
        "end_to_end_fps": e2e["fps"],
        "export_details": {"scripted_vs_eager": ratio, "end_to_end": e2e, "tracked_vs_python": one_file,
                           "rois": num_rois, "detections": num_detections},
    }


def _size(text: str) -> tuple[int, int]:
    h, _, w = text.lower().partition("x")
    return int(h), int(w)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--device", default="cpu", help="cpu or cuda[:N]")
    parser.add_argument("--half", action="store_true", help="float16 export for the end-to-end runs (CUDA)")
    parser.add_argument("--config", default="cfg9", help="Table-3 configuration (default cfg9, the paper's model)")
    parser.add_argument("--ratio-size", type=_size, default=HALF_SIZE, metavar="HxW", help="frame size of the ratio")
    parser.add_argument("--ratio-window", type=int, default=2, metavar="T", help="window of the ratio (default 2)")
    parser.add_argument("--window", type=int, default=4, metavar="T", help="end-to-end window (default 4)")
    parser.add_argument("--frames", type=int, default=6, metavar="N", help="end-to-end frames per size (default 6)")
    parser.add_argument("--rois", type=int, default=100, help="proposals per frame (fixed workload)")
    parser.add_argument("--detections", type=int, default=20, help="detections per frame (fixed workload)")
    parser.add_argument("--repeats", type=int, default=3, help="timed calls per variant for the ratio")
    parser.add_argument("--no-end-to-end", action="store_true", help="time the network variants only")
    parser.add_argument("--no-exported-program", action="store_true", help="leave out the .pt2 export")
    parser.add_argument("--no-tracked", action="store_true", help="leave out the one-file runner vs the Python runner")
    parser.add_argument("--tracked-size", type=_size, default=(96, 320), metavar="HxW",
                        help="clip size of the one-file vs Python runner comparison (default 96x320)")
    parser.add_argument("--tracked-frames", type=int, default=8, metavar="N", help="clip frames (default 8)")
    args = parser.parse_args(argv)
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        raise SystemExit(f"--device {args.device}: CUDA is not available")
    if args.half and not args.device.startswith("cuda"):
        raise SystemExit("--half needs --device cuda (torchvision has no float16 CPU kernels)")
    result = export_results(
        args.device, args.config, args.half, args.ratio_size, args.ratio_window, args.window, args.frames,
        args.rois, args.detections, args.repeats, not args.no_end_to_end, not args.no_exported_program,
        not args.no_tracked, args.tracked_size, args.tracked_frames,
    )
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        d = result["export_details"]
        r = d["scripted_vs_eager"]
        print(f"{args.config} scripted/eager at {r['size'][0]}x{r['size'][1]}, T={r['window']}: "
              f"{r['scripted_s']:.3f} s / {r['eager_s']:.3f} s = {r['ratio']:.3f}")
        if "exported_s" in r:
            print(f"{args.config} exported program/eager: {r['exported_s']:.3f} s / {r['eager_s']:.3f} s = "
                  f"{r['exported_over_eager']:.3f} (/scripted {r['exported_over_scripted']:.3f})")
        print("frames/s: " + ", ".join(f"{name} {fps:.3f}" for name, fps in r["fps"].items()))
        t = d["tracked_vs_python"]
        if t is not None:
            print(f"one-file runner vs Python runner, {t['frames']} frames of the real video at {t['size'][0]}x{t['size'][1]}: "
                  f"{t['fps']['one_file']:.3f} / {t['fps']['python']:.3f} frames/s = {t['one_file_over_python_fps']:.3f}"
                  f" (same txt: {t['same_txt']}, {t['objects']} objects)")
        for name, item in d["end_to_end"]["details"].items():
            print(f"end-to-end {name} {item['size'][0]}x{item['size'][1]}: {item['fps']:.3f} fps "
                  f"(network {item['network_fps']:.3f} fps, {item['frames']} frames, {item['objects']} objects)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
