"""Training-step speed of the demo config on this CPU: each speed option against the step before it.

Builds the demo's model and data module (``configs/demo.yaml``, procedural data at the demo's
size, a few sequences generated into a temporary folder), then times full optimiser steps
(forward, backward, Adam) on the same windows for, in order:

1. ``baseline``: torchvision's RoIAlign kernel, the 1024-wide FPN box head, contiguous tensors;
2. ``+separable_roi_align``: RoIAlign as matrix products while training on the CPU (the default);
3. ``+box_head_256``: ``network.fpn_box_head_dim: 256``;
4. ``+channels_last``: the network's weights and frames in channels-last (NHWC) memory layout.
   Measured only: torch 2.14.1 crashes (segfault) in the backward pass of some channels-last
   convs on the CPU (a 1x1 stride-2 conv from 8 to 16 channels), so training does not use it.

Every variant starts from the same weights (``--checkpoint``, e.g. a demo run's ``last.ckpt``,
makes the step representative of late training, when the RPN finds the objects and the mask head
sees many positives; weights that do not fit a variant's shapes stay at their initialisation).
Reports seconds per step (median of ``--repeats`` timed blocks) and each one's speed-up over the
baseline, measured in the same process.

    python bench/train_step.py [--checkpoint runs/demo/checkpoints/demo/last.ckpt] [--threads 2] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import segtrack.models.roi_align as roi_align_module  # noqa: E402
from segtrack.training.cli import SegTrackCLI  # noqa: E402

VARIANTS = [
    ("baseline", {"separable": False, "box_head": 1024, "channels_last": False}),
    ("+separable_roi_align", {"separable": True, "box_head": 1024, "channels_last": False}),
    ("+box_head_256", {"separable": True, "box_head": 256, "channels_last": False}),
    ("+channels_last", {"separable": True, "box_head": 256, "channels_last": True}),
]


def build(data_root: Path, workdir: Path, box_head: int, channels_last: bool) -> tuple:
    args = [
        "--config", str(REPO / "configs" / "demo.yaml"),
        "--data.init_args.root", str(data_root),
        "--data.init_args.generate_procedural.sequences", "6",
        "--data.init_args.generate_procedural.val_sequences", "1",
        "--data.init_args.num_workers", "0",
        "--model.init_args.network.fpn_box_head_dim", str(box_head),
        "--checkpoint_root", str(workdir / "ck"), "--log_root", str(workdir / "tb"),
    ]
    cli = SegTrackCLI(args=args, run=False)
    module = cli.model
    if channels_last:
        module.net = module.net.to(memory_format=torch.channels_last)
    return module, cli.datamodule


def time_steps(module, batches: list, warmup: int, steps: int, repeats: int) -> float:
    opt = torch.optim.Adam(module.parameters(), 1e-4)
    module.train()

    def step(batch) -> None:
        loss = sum(module._window_losses(batch).values())
        opt.zero_grad()
        loss.backward()
        opt.step()

    for b in batches[:warmup]:
        step(b)
    blocks = []
    for _ in range(repeats):
        start = time.perf_counter()
        for b in batches[warmup : warmup + steps]:
            step(b)
        blocks.append((time.perf_counter() - start) / steps)
    return statistics.median(blocks)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", type=Path, default=None, help="start every variant from these weights")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--steps", type=int, default=15, help="timed steps per block")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore")
    torch.set_num_threads(args.threads)
    state = None
    if args.checkpoint is not None:
        if not args.checkpoint.is_file():
            parser.error(f"--checkpoint: {args.checkpoint} not found")
        state = torch.load(args.checkpoint, map_location="cpu", weights_only=True)["state_dict"]
    separable = roi_align_module.separable_roi_align
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(tmp)
        batches = None
        for name, opts in VARIANTS:
            torch.manual_seed(0)
            module, datamodule = build(workdir / "data", workdir, opts["box_head"], opts["channels_last"])
            if batches is None:
                datamodule.prepare_data()
                datamodule.setup("fit")
                it = iter(datamodule.train_dataloader())
                batches = [next(it) for _ in range(5 + args.steps)]
            if state is not None:
                own = module.state_dict()
                module.load_state_dict({k: v for k, v in state.items() if k in own and own[k].shape == v.shape}, strict=False)
            # The baseline pools with torchvision's kernel: route pool_rois' separable branch to it.
            roi_align_module.separable_roi_align = separable if opts["separable"] else (
                lambda f, r, s, scale, ratio: roi_align_module.roi_align(f, r, [s, s], scale, ratio, True))
            used = batches
            if opts["channels_last"]:
                used = [[(im.contiguous(memory_format=torch.channels_last), t, info) for im, t, info in b] for b in batches]
            results[name] = time_steps(module, used, 5, args.steps, args.repeats)
        roi_align_module.separable_roi_align = separable
    base = results["baseline"]
    report = {name: {"s_per_step": round(t, 4), "speedup_vs_baseline": round(base / t, 3)} for name, t in results.items()}
    report["threads"] = args.threads
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        for name, t in results.items():
            print(f"{name:24s} {t:.4f} s/step  {base / t:.2f}x the baseline")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
