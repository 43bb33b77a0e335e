"""Speed and accuracy of segtrack's mask paste against torchvision's, same inputs, same process.

Inputs: real KITTI MOTS masks (``../shared/data/kitti_mots`` or ``--data``) of one val frame per
``--frames`` step at full resolution (375x1242) and at ``--scale``; each gt mask is projected
into its tight box as a 28x28 target (what a perfect mask head would predict) and pasted back
with :func:`segtrack.models.paste_masks` (pixel-exact) and with torchvision's
``paste_masks_in_image`` (the legacy Mask R-CNN convention). Reports the mean mask IoU against
the ground truth for both, and the wall time of ours over torchvision's (best of ``--repeats``).

    python bench/mask_paste.py [--json] [--repeats 5] [--scale 0.25]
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
from segtrack.models import paste_masks, project_masks  # noqa: E402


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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data" / "kitti_mots")
    parser.add_argument("--sequence", default="0019")
    parser.add_argument("--frames", type=int, default=50, help="every N-th frame of the sequence")
    parser.add_argument("--scale", type=float, default=0.25, help="second resolution (small objects)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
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
