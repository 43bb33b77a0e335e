"""Milliseconds per frame of every stage of the real inference path, configurations side by side.

    decode -> resize/normalise -> backbone (PONO's share separately) -> temporal module -> RPN
      -> box head -> mask head -> mask paste -> association vectors -> masks to the source size
      -> tracker -> writers

Each repetition reads the next window of ``--window`` frames of a real video (``VideoSource``:
decode and BGR -> RGB), resizes them to the network input (``--height`` x ``--width``, as
:func:`segtrack.pipeline.stream_detections` does: ``cv2.resize`` INTER_AREA, uint8 -> float in
[0, 1]), runs ``SegTrackNet.stream`` on the window with the state the previous window left,
turns the emitted frames' detections into ``FrameDetections`` at the video's size
(:func:`segtrack.pipeline.frame_detections`), tracks them (``segtrack.tracking.Tracker``) and
writes them (``MotsTxtWriter`` and ``OverlayRenderer`` + ``OverlayVideoWriter``, into a temporary
folder). Configurations run interleaved repetition by repetition, so a change of machine load
hits them alike.

The network stages are timed inside the real ``stream`` call, not a copy of it: the submodules
and methods that ``SegTrackNet`` and ``TrackRoIHeads`` call (``transform``, ``backbone``,
``temporal``, ``rpn``, ``box_roi_pool`` / ``box_head`` / ``box_predictor`` /
``postprocess_detections``, ``_mask_features`` / ``_mask_logits`` / ``_refined``, ``_embed``,
``transform.postprocess``) are wrapped on the instance, and each stage gets its exclusive time
(a nested timed call is not counted twice). What no wrapper covers (input checks, the RoI heads'
glue such as ``maskrcnn_inference``) is ``network_other``, by difference. PONO is no module of its
own (it runs inside every residual block), so its share is by difference too: the backbone is
timed with and without PONO (the same configuration with ``pono_stages: []``, same weights) on one
frame of the window, and that fraction of the in-network backbone time is reported as ``pono``.
On CUDA every timed call synchronises on entry and exit, which removes some overlap between
kernels: the stage sum is an upper bound of an unprofiled forward.

Per frame. Frames are decoded and resized once each (time / T). The network runs once per window
and emits ``keep`` frames of it (the temporal module's rule, :func:`segtrack.pipeline.default_keep`;
overlapping windows make a frame pass the network T / keep times), so the network stages and the
per-frame work after it are divided by ``keep``: the steady-state cost of one output frame.
Every stage is the minimum over ``--reps`` repetitions (load only ever adds time);
``total_ms_per_frame`` is the sum of a configuration's stages.

Workload. Untrained weights would let the scores decide how much the heads and the tracker do, so
the work is fixed as in ``bench/model_speed.py``: ``SegTrackNet.fix_workload`` (exactly ``--rois``
proposals and ``--detections`` detections per frame) and a tracker that keeps every detection
(score thresholds 0). The numbers are "this machine, this size, this workload".

``--score-floor F`` measures the tracker's score floor on that workload: every configuration
runs a second time (column ``<name>@F``, same weights, interleaved with the first) whose tracker
thresholds are ``F`` and whose network (``TrackRoIHeads.min_output_score``) and
``frame_detections`` leave the detections below ``F`` out, as a run does for its tracker's lowest
threshold; ``detections_kept_per_frame`` says how many of the ``--detections`` remained. Untrained
scores lie near 1 / num_classes, so ``F`` there picks a share of the fixed workload, not a
trained network's; ``bench/mask_paste.py --checkpoint`` measures a trained one.

    python bench/stage_profile.py                                    # cfg1 and cfg9, 375x1242, T=8
    python bench/stage_profile.py --height 64 --width 128 --window 2 --reps 1 --json
    python bench/stage_profile.py --device cuda --half --config cfg9 configs/kitti_mots/table3_cfg1.yaml

``--config`` takes Table-3 names (cfg1..cfg9) or YAML files: a training config (its
``model.init_args.network``) or a plain ``ModelConfig`` mapping.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from contextlib import ExitStack, nullcontext
from pathlib import Path
from typing import Any, Callable, Iterator

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
import yaml  # noqa: E402

from segtrack.inference.sources import Frame, VideoSource  # noqa: E402
from segtrack.inference.writers import MotsTxtWriter, OverlayVideoWriter  # noqa: E402
from segtrack.models import TABLE3_CONFIGS, ModelConfig, build_model  # noqa: E402
from segtrack.pipeline import DEFAULT_MASK_THRESHOLD, DEFAULT_WINDOW, default_keep, frame_detections  # noqa: E402
from segtrack.pipeline.overlay import OverlayRenderer  # noqa: E402
from segtrack.tracking import Tracker, TrackerConfig  # noqa: E402

DEFAULT_VIDEO = REPO.parent / "shared" / "data" / "videos" / "car-detection.mp4"

#: Stage names in the order of the data flow; every configuration reports all of them.
STAGES = (
    "decode",
    "resize_normalise",
    "backbone",
    "pono",
    "temporal",
    "rpn",
    "box_head",
    "mask_head",
    "mask_paste",
    "association",
    "network_other",
    "to_source_size",
    "tracker",
    "writers",
)
NETWORK_STAGES = STAGES[1:11]  # what runs inside SegTrackNet.stream (resize_normalise: its transform part)
#: How each stage is measured, printed under the table and stored in the JSON.
STAGE_NOTES = {
    "decode": "VideoSource: cv2 grab/retrieve + BGR->RGB, per decoded frame",
    "resize_normalise": "cv2.resize INTER_AREA + uint8->float/255 (per decoded frame) + SegTrackTransform normalise/pad (per emitted frame)",
    "backbone": "backbone forward minus PONO's share",
    "pono": "by difference: backbone with vs without PONO (pono_stages [] twin, one frame), as a share of the backbone time",
    "temporal": "temporal module, every feature level",
    "rpn": "RPN head, anchors, proposal selection",
    "box_head": "box RoIAlign + box head + predictor + postprocess_detections (both box-head passes in eval)",
    "mask_head": "TrackRoIHeads._mask_features/_mask_logits/_refined",
    "mask_paste": "SegTrackTransform.postprocess (box-frame masks pasted into the input frame)",
    "association": "TrackRoIHeads._embed (mask-weighted pool or RoI features -> association head)",
    "network_other": "by difference: stream() and RoI-head glue no wrapper covers (checks, maskrcnn_inference, splits)",
    "to_source_size": "pipeline.frame_detections: boxes scaled, masks resized to the video size and thresholded",
    "tracker": "Tracker.update, every detection kept (score thresholds 0; F in a --score-floor column)",
    "writers": "MotsTxtWriter.write_frame + OverlayRenderer.render + OverlayVideoWriter.write",
}
BY_DIFFERENCE = ("pono", "network_other")

#: The tracker keeps every detection: a fixed workload whatever the untrained scores are.
TRACK_EVERYTHING = {
    "classes": {
        "car": {"score_threshold": 0.0, "max_embedding_distance": 1000.0},
        "pedestrian": {"score_threshold": 0.0, "max_embedding_distance": 1000.0},
    }
}


def load_config(spec: str) -> tuple[str, ModelConfig]:
    """``(name, ModelConfig)`` for a Table-3 name or a YAML file (training config or ModelConfig mapping)."""
    if spec in TABLE3_CONFIGS:
        return spec, TABLE3_CONFIGS[spec]
    path = Path(spec)
    if not path.is_file():
        raise SystemExit(f"stage_profile: --config {spec}: neither a Table-3 name ({', '.join(TABLE3_CONFIGS)}) nor a file")
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise SystemExit(f"stage_profile: --config {path}: cannot read YAML ({' '.join(str(err).split())})") from err
    if isinstance(data, dict) and isinstance(data.get("model"), dict):
        model = data["model"]
        data = (model.get("init_args") or model).get("network")
        if not isinstance(data, dict):
            raise SystemExit(f"stage_profile: --config {path}: model.init_args.network must be a mapping of ModelConfig keys")
    if not isinstance(data, dict):
        raise SystemExit(f"stage_profile: --config {path}: expected a training config or a ModelConfig mapping")
    try:
        return path.stem, ModelConfig.from_dict(dict(data))
    except (TypeError, ValueError) as err:
        raise SystemExit(f"stage_profile: --config {path}: {err}") from err


class StageClock:
    """Exclusive time per stage of wrapped calls: a call's time minus that of the timed calls inside it."""

    def __init__(self, sync: Callable[[], None]) -> None:
        self.sync = sync
        self.seconds: dict[str, float] = {}
        self._stack: list[list[float]] = []  # per open call: [time of timed calls inside it]
        self.missing: list[str] = []

    def wrap(self, owner: Any, attr: str, stage: str, label: str) -> None:
        """Time ``owner.attr`` (a module's ``forward`` or a method) as ``stage``; a missing attribute
        is recorded in ``missing`` (its time then lands in the enclosing stage)."""
        original = getattr(owner, attr, None) if owner is not None else None
        if original is None:
            self.missing.append(label)
            return
        clock = self

        def timed(*args: Any, **kwargs: Any) -> Any:
            clock.sync()
            start = time.perf_counter()
            clock._stack.append([0.0])
            try:
                return original(*args, **kwargs)
            finally:
                clock.sync()
                elapsed = time.perf_counter() - start
                inner = clock._stack.pop()[0]
                clock.seconds[stage] = clock.seconds.get(stage, 0.0) + elapsed - inner
                if clock._stack:
                    clock._stack[-1][0] += elapsed

        # an instance attribute shadows the class's method (nn.Module.__call__ looks up self.forward)
        owner.__dict__[attr] = timed

    def take(self) -> dict[str, float]:
        out, self.seconds = self.seconds, {}
        return out


def tracker_keeping(floor: float) -> dict[str, Any]:
    """The tracker config of the workload: every detection scoring ``>= floor`` is kept."""
    classes = {name: dict(options, score_threshold=floor) for name, options in TRACK_EVERYTHING["classes"].items()}
    return {"classes": classes}


def instrument(model: torch.nn.Module, clock: StageClock) -> None:
    heads = model.roi_heads
    clock.wrap(model, "stream", "network_other", "SegTrackNet.stream")
    clock.wrap(model.transform, "forward", "resize_normalise", "transform.forward")
    clock.wrap(model.transform, "postprocess", "mask_paste", "transform.postprocess")
    clock.wrap(model.backbone, "forward", "backbone", "backbone.forward")
    clock.wrap(model.temporal, "forward", "temporal", "temporal.forward")
    clock.wrap(model.rpn, "forward", "rpn", "rpn.forward")
    clock.wrap(heads, "forward", "network_other", "roi_heads.forward")
    for name in ("box_roi_pool", "box_head", "box_predictor"):
        clock.wrap(getattr(heads, name, None), "forward", "box_head", f"roi_heads.{name}.forward")
    clock.wrap(heads, "postprocess_detections", "box_head", "roi_heads.postprocess_detections")
    for name in ("_mask_features", "_mask_logits", "_refined"):
        clock.wrap(heads, name, "mask_head", f"roi_heads.{name}")
    clock.wrap(heads, "_embed", "association", "roi_heads._embed")


class Video:
    """Frames of a video in a loop (reopened at its end), with the decode time of each."""

    def __init__(self, path: Path) -> None:
        self.source = VideoSource(path)
        self._it: Iterator[Frame] = iter(self.source)
        self.index = 0  # frames handed out so far (a running frame number for the writers)

    def read(self) -> tuple[Frame, float]:
        start = time.perf_counter()
        try:
            frame = next(self._it)
        except StopIteration:
            self._it = iter(self.source)
            frame = next(self._it)
        seconds = time.perf_counter() - start
        self.index += 1
        return Frame(self.index - 1, frame.image), seconds


class Profiled:
    """One configuration: its instrumented network, PONO twin, tracker and writers."""

    def __init__(self, name: str, cfg: ModelConfig, args: argparse.Namespace, device: torch.device, out: Path,
                 stack: ExitStack, floor: float = 0.0) -> None:
        self.name, self.cfg, self.args, self.device, self.floor = name, cfg, args, device, floor
        torch.manual_seed(0)
        self.model = build_model(cfg).to(device).eval()
        self.model.fix_workload(args.rois, args.detections)
        self.model.roi_heads.min_output_score = floor
        self.plain_backbone: torch.nn.Module | None = None
        if cfg.pono_stages:
            torch.manual_seed(0)
            twin = build_model(cfg.replace(pono_stages=[])).backbone
            try:  # same weights where the shapes agree (shortcut-mode PONO adds no parameters)
                twin.load_state_dict(self.model.backbone.state_dict())
            except RuntimeError:
                pass  # concat mode: extra input channels; the cost does not depend on the values
            self.plain_backbone = twin.to(device).eval()
        self.keep, self.offset = default_keep(cfg, args.window)
        self.clock = StageClock(lambda: _sync(device))
        instrument(self.model, self.clock)
        self.tracker = Tracker(TrackerConfig.from_dict(tracker_keeping(floor)))
        self.video = Video(args.video)
        self.txt = stack.enter_context(MotsTxtWriter(out / f"{name}.txt"))
        self.renderer = OverlayRenderer()
        self.overlay: OverlayVideoWriter | None = None
        self.stack, self.out = stack, out
        self.state: list[torch.Tensor] = []
        self.written = 0  # txt lines (tracked objects) over every window, warm-up included
        self.source_size: tuple[int, int] | None = None
        self.kept: list[int] = []  # detections per emitted frame left after the score floor

    def rep(self) -> dict[str, float]:
        """One window through the whole path: ms per frame of every stage."""
        args, sync = self.args, (lambda: _sync(self.device))
        t = args.window
        frames: list[Frame] = []
        decode = 0.0
        for _ in range(t):
            frame, seconds = self.video.read()
            frames.append(frame)
            decode += seconds
        h, w = frames[0].size
        self.source_size = (h, w)
        start = time.perf_counter()
        small = [cv2.resize(f.image, (args.width, args.height), interpolation=cv2.INTER_AREA) for f in frames]
        images = torch.from_numpy(np.stack(small)).to(self.device).permute(0, 3, 1, 2).float().div_(255.0)
        sync()
        prepare = time.perf_counter() - start

        self.clock.take()
        autocast = torch.autocast("cuda", dtype=torch.float16) if args.half else nullcontext()
        with torch.inference_mode(), autocast:
            detections, self.state = self.model.stream(images, self.state, self.keep)
            net = self.clock.take()
            pono_share = self._pono_share(images[:1])
            self.clock.take()  # the wrapped calls of the PONO measurement are not part of the path
        if len(detections) != t:
            raise SystemExit(f"stage_profile: {self.name}: stream returned {len(detections)} frames for a window of {t}")
        got = [int(d["boxes"].shape[0]) for d in detections]
        if self.floor <= 0.0 and any(g != args.detections for g in got):
            raise SystemExit(f"stage_profile: {self.name}: {got} detections per frame, expected {args.detections}")
        self.kept.extend(got[self.offset:self.offset + self.keep])

        convert = track = write = 0.0
        emb_dim = int(self.cfg.embedding_dim)
        for j in range(self.offset, self.offset + self.keep):
            start = time.perf_counter()
            dets = frame_detections(detections[j], (h, w), (args.height, args.width), DEFAULT_MASK_THRESHOLD, emb_dim,
                                    self.floor)
            convert += time.perf_counter() - start
            start = time.perf_counter()
            tracked = self.tracker.update(dets)
            track += time.perf_counter() - start
            start = time.perf_counter()
            self.written += self.txt.write_frame(frames[j].index, tracked, h, w)
            if self.overlay is None:
                self.overlay = self.stack.enter_context(
                    OverlayVideoWriter(self.out / f"{self.name}_overlay.mp4", self.video.source.fps, (h, w)))
            self.overlay.write(self.renderer.render(frames[j].image, tracked))
            write += time.perf_counter() - start

        keep = float(self.keep)
        backbone = net.get("backbone", 0.0)
        ms = {
            "decode": decode / t,
            "resize_normalise": prepare / t + net.get("resize_normalise", 0.0) / keep,
            "backbone": backbone * (1.0 - pono_share) / keep,
            "pono": backbone * pono_share / keep,
            "to_source_size": convert / keep,
            "tracker": track / keep,
            "writers": write / keep,
        }
        for stage in ("temporal", "rpn", "box_head", "mask_head", "mask_paste", "association", "network_other"):
            ms[stage] = net.get(stage, 0.0) / keep
        return {stage: 1000.0 * ms[stage] for stage in STAGES}

    def _pono_share(self, frame: torch.Tensor) -> float:
        """Fraction of the backbone's time that PONO takes, from one frame (0 without PONO)."""
        if self.plain_backbone is None:
            return 0.0
        x = self.model.transform(frame)[0].tensors
        timings = []
        for module in (self.model.backbone, self.plain_backbone):
            _sync(self.device)
            start = time.perf_counter()
            module(x)
            _sync(self.device)
            timings.append(time.perf_counter() - start)
        with_pono, plain = timings
        return min(1.0, max(0.0, (with_pono - plain) / with_pono)) if with_pono > 0 else 0.0


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def measure(args: argparse.Namespace) -> dict[str, Any]:
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit("stage_profile: --device cuda but CUDA is not available")
    if args.half and device.type != "cuda":
        raise SystemExit("stage_profile: --half needs --device cuda (float16 autocast runs on CUDA only)")
    specs = [load_config(s) for s in args.config]
    names = [n for n, _ in specs]
    if len(set(names)) != len(names):
        raise SystemExit(f"stage_profile: --config names repeat ({names}); each configuration needs its own column")
    columns = [(n, cfg, 0.0) for n, cfg in specs]
    if args.score_floor > 0.0:
        columns += [(f"{n}@{args.score_floor:g}", cfg, args.score_floor) for n, cfg in specs]
        names = [n for n, _, _ in columns]
    samples: dict[str, list[dict[str, float]]] = {n: [] for n in names}
    with tempfile.TemporaryDirectory(prefix="stage_profile.") as tmp, ExitStack() as stack:
        runs = [Profiled(n, cfg, args, device, Path(tmp), stack, floor) for n, cfg, floor in columns]
        for _ in range(args.warmup):
            for run in runs:
                run.rep()
        for _ in range(args.reps):
            for run in runs:  # interleaved: a change of load hits every configuration alike
                samples[run.name].append(run.rep())
        missing = sorted({m for run in runs for m in run.clock.missing})
        written = {run.name: run.written for run in runs}
        kept = {run.name: round(sum(run.kept) / max(1, len(run.kept)), 2) for run in runs}
        windows = {run.name: {"window": args.window, "keep": run.keep, "offset": run.offset} for run in runs}
        source = list(runs[0].source_size or (0, 0))
    configs = {n: {s: round(min(r[s] for r in samples[n]), 4) for s in STAGES} for n in names}
    result: dict[str, Any] = {
        "input": [args.window, args.height, args.width],
        "source_size": source,
        "video": str(args.video),
        "device": str(device) + (f" ({torch.cuda.get_device_name(device)})" if device.type == "cuda" else ""),
        "half": bool(args.half),
        "rois": args.rois,
        "detections": args.detections,
        "score_floor": args.score_floor,
        "detections_kept_per_frame": kept,
        "reps": args.reps,
        "threads": torch.get_num_threads(),
        "windows": windows,
        "objects_written": written,
        "configs": configs,
        "total_ms_per_frame": {n: round(sum(configs[n].values()), 4) for n in names},
        "network_ms_per_frame": {n: round(sum(configs[n][s] for s in NETWORK_STAGES), 4) for n in names},
        "stages": dict(STAGE_NOTES),
        "by_difference": list(BY_DIFFERENCE),
    }
    if missing:
        result["not_timed_separately"] = missing  # their time is in the enclosing stage
    return result


def print_table(result: dict[str, Any]) -> None:
    names = list(result["configs"])
    t, h, w = result["input"]
    sh, sw = result["source_size"]
    precision = "fp16 autocast" if result["half"] else "fp32"
    print(f"input T={t} {h}x{w} from a {sh}x{sw} video, {result['device']}, {precision}, "
          f"{result['rois']} RoIs / {result['detections']} detections per frame, min over {result['reps']} reps")
    print("windows: " + ", ".join(f"{n} keep {v['keep']} of {v['window']}" for n, v in result["windows"].items())
          + " (network ms are per emitted frame)")
    if result["score_floor"] > 0.0:
        print(f"score floor {result['score_floor']}: detections kept per frame "
              + ", ".join(f"{n} {k}" for n, k in result["detections_kept_per_frame"].items()))
    base = names[0]
    ratio_cols = [f"{n}/{base}" for n in names[1:]]
    header = f"{'stage':<18}" + "".join(f"{n:>12}" for n in names) + "".join(f"{c:>14}" for c in ratio_cols)
    print(header)

    def row(label: str, values: dict[str, float]) -> None:
        ratios = [values[n] / values[base] if values[base] > 0 else math.nan for n in names[1:]]
        marked = label + (" *" if label in BY_DIFFERENCE else "")
        print(f"{marked:<18}" + "".join(f"{values[n]:>12.2f}" for n in names) + "".join(f"{r:>14.2f}" for r in ratios))

    for stage in STAGES:
        row(stage, {n: result["configs"][n][stage] for n in names})
    print("-" * len(header))
    row("network", result["network_ms_per_frame"])
    row("total", result["total_ms_per_frame"])
    print("ms per frame; * = by difference. " + "; ".join(f"{s}: {STAGE_NOTES[s]}" for s in BY_DIFFERENCE))
    if result.get("not_timed_separately"):
        print("not found, timed inside the enclosing stage: " + ", ".join(result["not_timed_separately"]))


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", nargs="+", default=["cfg1", "cfg9"], metavar="CFG",
                        help="Table-3 names (cfg1..cfg9) or YAML files; the first is the ratios' baseline")
    parser.add_argument("--height", type=int, default=375)
    parser.add_argument("--width", type=int, default=1242)
    parser.add_argument("--window", type=int, default=DEFAULT_WINDOW, help=f"frames per window T (default {DEFAULT_WINDOW})")
    parser.add_argument("--rois", type=int, default=32, help="proposals per frame (fixed)")
    parser.add_argument("--detections", type=int, default=16, help="detections per frame (fixed)")
    parser.add_argument("--reps", type=int, default=2, help="timed windows per configuration")
    parser.add_argument("--warmup", type=int, default=1, help="untimed windows per configuration first")
    parser.add_argument("--device", default="cpu", help="cpu or cuda[:i]")
    parser.add_argument("--half", action="store_true", help="float16 autocast (CUDA only), as infer.py --half")
    parser.add_argument("--video", type=Path, default=DEFAULT_VIDEO, help="video to decode (default: the real sample video)")
    parser.add_argument("--score-floor", type=float, default=0.0, metavar="F",
                        help="tracker threshold F; the network and the resize leave detections below F out "
                             "(default 0: every detection)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON only")
    args = parser.parse_args(argv)
    for name in ("height", "width", "window", "rois", "detections", "reps"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    if not 0.0 <= args.score_floor <= 1.0:
        parser.error(f"--score-floor must be a score in [0, 1], got {args.score_floor}")
    if args.warmup < 0:
        parser.error(f"--warmup must be >= 0, got {args.warmup}")
    if args.detections > 2 * args.rois:
        parser.error("--detections cannot exceed 2 x --rois (two classes per RoI)")
    if not args.video.is_file():
        parser.error(f"--video {args.video}: file not found")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    result = measure(args)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print_table(result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
