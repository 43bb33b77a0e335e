"""Speed and accuracy of segtrack's mask paste against torchvision's, same inputs, same process.

Inputs: real KITTI MOTS masks (``../shared/data/kitti_mots`` or ``--data``) of one val frame per
``--frames`` step at full resolution (375x1242) and at ``--scale``; each gt mask is projected
into its tight box as a 28x28 target (what a perfect mask head would predict) and pasted back
with :func:`segtrack.models.paste_masks` (pixel-exact) and with torchvision's
``paste_masks_in_image`` (the legacy Mask R-CNN convention). Reports the mean mask IoU against
the ground truth for both, and the wall time of ours over torchvision's (best of ``--repeats``).

    python bench/mask_paste.py [--json] [--repeats 5] [--scale 0.25]

With ``--checkpoint``, the gain of pasting only the masks the tracker can keep, on a trained
network's real score distribution: every sequence of ``--source`` (``--seqmap``) streams twice
in one process, as ``segtrack track`` streams it (:func:`segtrack.pipeline.stream_detections`),
once keeping every detection and once with ``min_score`` = the tracker's floor
(:func:`segtrack.pipeline.score_floor` of ``--tracker``, else the checkpoint's tracker). The two
passes alternate in order from sequence to sequence. Reported: detections per frame, ms per frame
of the network, of the paste inside it (``SegTrackTransform.postprocess``) and of the whole loop
(network + masks to the source size), and whether a tracker over both gives the same tracks.

    python bench/mask_paste.py --checkpoint D/checkpoints/demo/last.ckpt --source D/data \
        --seqmap D/data/seqmaps/val.seqmap --tracker D/tracker.yaml --json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from torchvision.models.detection.roi_heads import paste_masks_in_image, project_masks_on_boxes  # noqa: E402

from segtrack.data import read_mots_txt  # noqa: E402
from segtrack.inference.sources import open_sources  # noqa: E402
from segtrack.models import paste_masks, project_masks  # noqa: E402
from segtrack.pipeline import StreamOptions, resolve_tracker_config, score_floor, stream_detections  # noqa: E402
from segtrack.pipeline.checkpoint import CheckpointFile  # noqa: E402
from segtrack.tracking import Tracker  # noqa: E402


def load_frames(data: Path, sequence: str, step: int, scale: float) -> list[torch.Tensor]:
    seq = read_mots_txt(data / "instances_txt" / f"{sequence}.txt")
    out = []
    for f in sorted(seq.frames)[::step]:
        objs = [o for o in seq.frames.get(f, []) if o.class_id in (1, 2)]
        if not objs:
            continue
        masks = torch.from_numpy(np.stack([o.decode() for o in objs])).float()
        if scale != 1.0:
            h, w = masks.shape[-2:]
            masks = F.interpolate(masks[None], size=(int(h * scale), int(w * scale)), mode="nearest")[0]
        keep = masks.flatten(1).sum(1) >= 4
        if keep.any():
            out.append(masks[keep])
    return out


def boxes_of(masks: torch.Tensor) -> torch.Tensor:
    rows = []
    for m in masks:
        ys, xs = torch.where(m > 0)
        rows.append([xs.min().item(), ys.min().item(), xs.max().item() + 1.0, ys.max().item() + 1.0])
    return torch.tensor(rows)


def run(frames: list[torch.Tensor], repeats: int) -> dict[str, float]:
    inputs = []
    for masks in frames:
        boxes = boxes_of(masks)
        idx = torch.arange(len(masks))
        inputs.append((masks, boxes, project_masks(masks, boxes, idx, 28)[:, None],
                       project_masks_on_boxes(masks, boxes, idx, 28)[:, None]))

    def ours() -> list[torch.Tensor]:
        return [paste_masks(p, b, m.shape[-2], m.shape[-1]) for m, b, p, _ in inputs]

    def theirs() -> list[torch.Tensor]:
        return [paste_masks_in_image(q, b, (m.shape[-2], m.shape[-1])) for m, b, _, q in inputs]

    def best(fn) -> tuple[float, list[torch.Tensor]]:
        times, result = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            result = fn()
            times.append(time.perf_counter() - t0)
        return min(times), result

    t_ours, pasted_ours = best(ours)
    t_theirs, pasted_theirs = best(theirs)

    def mean_iou(pasted: list[torch.Tensor]) -> float:
        ious = []
        for (m, _, _, _), p in zip(inputs, pasted):
            a, g = p[:, 0] > 0.5, m > 0.5
            ious += ((a & g).flatten(1).sum(1) / (a | g).flatten(1).sum(1).clamp(min=1)).tolist()
        return float(np.mean(ious))

    return {
        "masks": int(sum(len(m) for m, _, _, _ in inputs)),
        "iou_segtrack": round(mean_iou(pasted_ours), 4),
        "iou_torchvision": round(mean_iou(pasted_theirs), 4),
        "seconds_segtrack": round(t_ours, 4),
        "seconds_torchvision": round(t_theirs, 4),
        "time_ratio_segtrack_over_torchvision": round(t_ours / t_theirs, 3),
    }


class PasteClock:
    """Seconds spent in ``net.transform.postprocess`` (the paste), wrapped on the instance."""

    def __init__(self, net: torch.nn.Module) -> None:
        self.seconds = 0.0
        original = net.transform.postprocess

        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - t0

        net.transform.__dict__["postprocess"] = timed


def _tracked_key(objects) -> list[tuple]:
    return [(o.track_id, o.class_id, o.score, o.crop.full().tobytes()) for o in objects]


def floor_gain(checkpoint: Path, source: Path, seqmap: Path | None, tracker: Path | None,
               max_frames: int | None) -> dict:
    """Both passes over every sequence (see the module docstring); totals and per-frame means."""
    loaded = CheckpointFile(checkpoint).load()
    settings = StreamOptions().settings(loaded)
    net = loaded.module.eval()
    tracker_cfg = resolve_tracker_config(str(tracker) if tracker is not None else None, loaded.recorded_tracker)
    floor = score_floor(tracker_cfg)
    paste = PasteClock(net)
    passes = {"all": 0.0, "floor": floor}
    totals = {name: {"frames": 0, "detections": 0, "loop_s": 0.0, "network_s": 0.0, "paste_s": 0.0} for name in passes}
    identical = True
    sources = open_sources(source, seqmap, max_frames)
    for k, src in enumerate(sources):
        order = list(passes) if k % 2 == 0 else list(passes)[::-1]
        tracks: dict[str, list] = {}
        for name in order:
            info: dict = {}
            run, out = Tracker(tracker_cfg), []
            paste.seconds = 0.0
            loop = 0.0
            t0 = time.perf_counter()
            for _, dets in stream_detections(net, loaded.config, src, settings.window, settings.keep, settings.offset,
                                             "cpu", False, None, settings.mask_threshold, info, min_score=passes[name]):
                loop += time.perf_counter() - t0
                totals[name]["frames"] += 1
                totals[name]["detections"] += len(dets)
                out.append(_tracked_key(run.update(dets)))
                t0 = time.perf_counter()
            totals[name]["loop_s"] += loop
            totals[name]["network_s"] += info["net_seconds"]
            totals[name]["paste_s"] += paste.seconds
            tracks[name] = out
        identical = identical and tracks["all"] == tracks["floor"]
    per_frame = {}
    for name, t in totals.items():
        n = max(1, t["frames"])
        per_frame[name] = {"detections": round(t["detections"] / n, 2),
                           "loop_ms": round(1000 * t["loop_s"] / n, 3),
                           "network_ms": round(1000 * t["network_s"] / n, 3),
                           "paste_ms": round(1000 * t["paste_s"] / n, 3),
                           "to_source_and_input_ms": round(1000 * (t["loop_s"] - t["network_s"]) / n, 3)}
    return {
        "checkpoint": str(checkpoint),
        "sequences": len(sources),
        "frames": totals["all"]["frames"],
        "score_floor": floor,
        "threads": torch.get_num_threads(),
        "per_frame": per_frame,
        "loop_ratio_floor_over_all": round(totals["floor"]["loop_s"] / totals["all"]["loop_s"], 4),
        "paste_ratio_floor_over_all": round(totals["floor"]["paste_s"] / totals["all"]["paste_s"], 4),
        "paste_share_all": round(totals["all"]["paste_s"] / totals["all"]["loop_s"], 4),
        "paste_share_floor": round(totals["floor"]["paste_s"] / totals["floor"]["loop_s"], 4),
        "tracks_identical": identical,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, help="a trained checkpoint: measure the score floor instead")
    parser.add_argument("--source", type=Path, help="with --checkpoint: a dataset root")
    parser.add_argument("--seqmap", type=Path, help="with --checkpoint: the sequences of --source")
    parser.add_argument("--tracker", type=Path, help="with --checkpoint: tracker YAML (default: the checkpoint's)")
    parser.add_argument("--max-frames", type=int, help="with --checkpoint: frames per sequence at most")
    parser.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data" / "kitti_mots")
    parser.add_argument("--sequence", default="0019")
    parser.add_argument("--frames", type=int, default=50, help="every N-th frame of the sequence")
    parser.add_argument("--scale", type=float, default=0.25, help="second resolution (small objects)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.checkpoint is not None:
        for name in ("checkpoint", "source", "seqmap", "tracker"):
            path = getattr(args, name)
            if name == "source" and path is None:
                parser.error("--checkpoint needs --source (a dataset root)")
            if path is not None and not path.exists():
                parser.error(f"--{name} {path}: not found")
        if args.max_frames is not None and args.max_frames < 1:
            parser.error(f"--max-frames must be >= 1, got {args.max_frames}")
        report = floor_gain(args.checkpoint, args.source, args.seqmap, args.tracker, args.max_frames)
        print(json.dumps(report, indent=2) if args.json else
              f"score floor {report['score_floor']}: {report['per_frame']['all']['detections']} -> "
              f"{report['per_frame']['floor']['detections']} detections per frame; loop floor/all "
              f"{report['loop_ratio_floor_over_all']}, paste floor/all {report['paste_ratio_floor_over_all']}; "
              f"paste share {report['paste_share_all']} -> {report['paste_share_floor']}; "
              f"tracks identical: {report['tracks_identical']}")
        return 0 if report["tracks_identical"] else 1
    if not (args.data / "instances_txt").is_dir():
        print(f"bench/mask_paste.py: {args.data}: no instances_txt/ (pass --data)", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    report = {}
    for scale in (1.0, args.scale):
        frames = load_frames(args.data, args.sequence, args.frames, scale)
        report[f"scale_{scale}"] = run(frames, args.repeats)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        for key, r in report.items():
            print(f"{key}: {r['masks']} masks, mean IoU segtrack {r['iou_segtrack']:.4f} vs torchvision "
                  f"{r['iou_torchvision']:.4f}; time ratio segtrack/torchvision {r['time_ratio_segtrack_over_torchvision']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
