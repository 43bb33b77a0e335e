"""Cost of the integrity checks on load (zip CRCs + finite weights), checkpoint and export.

For two network sizes, a checkpoint in the layout ``SegTrackModule`` writes and an exported
TorchScript file are written to a temporary folder, then loaded alternately ``--repeats`` times:

- ``ckpt``: ``torch.load(weights_only=True)`` alone vs :func:`segtrack.training.read_checkpoint`
  (CRC pass, the same load, finite check, layout checks);
- ``export``: ``torch.jit.load`` alone vs :func:`segtrack.deploy.load_exported` (training
  checkpoint test, CRC pass, the same load, metadata, finite check).

Sizes: ``demo`` (``configs/demo.yaml``'s network: ResNet-18 at 1/4 width; the checkpoint holds
Adam's two moment buffers per parameter too, as Lightning saves them: 42 MB like the demo's
``last.ckpt``) and ``r50`` (the default ``ModelConfig``, Table 3 cfg9: ResNet-50+PONO; weights
only, 228 MB). Weights are random (seeded). Files are in
the page cache for every load (the second and later loads of a file, as in a real run that just
copied or wrote it); medians are reported with their ratio.

    .venv/bin/python bench/load_integrity.py [--json] [--repeats 5] [--sizes demo,r50]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import torch
import yaml

REPO = Path(__file__).resolve().parents[1]


def network_config(size: str) -> Any:
    from segtrack.models import ModelConfig

    if size == "demo":
        demo = yaml.safe_load((REPO / "configs" / "demo.yaml").read_text())
        return ModelConfig.from_dict(demo["model"]["init_args"]["network"])
    if size == "r50":
        return ModelConfig()
    raise SystemExit(f"--sizes: unknown size {size!r}; expected demo or r50")


def write_files(size: str, folder: Path) -> tuple[Path, Path]:
    from segtrack.deploy import ExportOptions, export_network
    from segtrack.models import build_model
    from segtrack.training.checkpoint import MODEL_CONFIG_KEY, NET_PREFIX

    torch.manual_seed(0)
    cfg = network_config(size)
    net = build_model(cfg).eval()
    state = {NET_PREFIX + k: v for k, v in net.state_dict().items()}
    params = [p for p in net.parameters()]
    optimizer_states = []
    if size == "demo":
        optimizer_states.append({
            "state": {i: {"step": torch.tensor(10.0), "exp_avg": torch.randn_like(p), "exp_avg_sq": torch.rand_like(p)}
                      for i, p in enumerate(params)},
            "param_groups": [{"lr": 1e-3, "params": list(range(len(params)))}],
        })
    ckpt = folder / f"{size}.ckpt"
    torch.save({"state_dict": state, "optimizer_states": optimizer_states, "epoch": 1, "global_step": 10,
                "hyper_parameters": {MODEL_CONFIG_KEY: cfg.to_dict()}}, ckpt)
    model = folder / f"{size}.pt"
    export_network(net, cfg, model, ExportOptions(window=2, verify=False))
    return ckpt, model


def median_times(fns: dict[str, Callable[[], Any]], repeats: int) -> dict[str, float]:
    for fn in fns.values():  # warm-up: page cache, lazy imports
        fn()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for key, fn in fns.items():
            start = time.perf_counter()
            fn()
            times[key].append(time.perf_counter() - start)
    return {k: statistics.median(v) for k, v in times.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--sizes", default="demo,r50")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)

    from segtrack.deploy import load_exported
    from segtrack.deploy.load import quiet_jit_deprecation
    from segtrack.training.checkpoint import read_checkpoint

    def jit_load(path: Path) -> Any:
        with quiet_jit_deprecation():
            return torch.jit.load(str(path), map_location="cpu", _extra_files={"meta.json": ""})

    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for size in args.sizes.split(","):
            ckpt, model = write_files(size, Path(tmp))
            c = median_times({"plain": lambda: torch.load(ckpt, map_location="cpu", weights_only=True),
                              "checked": lambda: read_checkpoint(ckpt)}, args.repeats)
            e = median_times({"plain": lambda: jit_load(model), "checked": lambda: load_exported(model)}, args.repeats)
            out[size] = {
                "ckpt": {"mb": round(ckpt.stat().st_size / 1e6, 1), "plain_s": round(c["plain"], 4),
                         "checked_s": round(c["checked"], 4), "ratio": round(c["checked"] / c["plain"], 2)},
                "export": {"mb": round(model.stat().st_size / 1e6, 1), "plain_s": round(e["plain"], 4),
                           "checked_s": round(e["checked"], 4), "ratio": round(e["checked"] / e["plain"], 2)},
            }
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for size, rows in out.items():
            for kind, r in rows.items():
                print(f"{size:5s} {kind:6s} {r['mb']:7.1f} MB  load {r['plain_s']:.3f} s  checked {r['checked_s']:.3f} s  "
                      f"x{r['ratio']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
