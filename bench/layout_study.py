"""Head layout (C4 against FPN) on the replay data: the run configs, then the table of their scores.

Two steps around the training and tracking commands (docs/speed.md lists the whole sequence):

    python bench/layout_study.py configs --out runs/layout [--base configs/replay_cpu.yaml] \\
        [--layouts fpn c4] [--seeds 0 1] [--tracker configs/tracker/default.yaml --score-threshold 0.5] [--overwrite]
    python bench/layout_study.py table runs/layout/eval_replay-fpn-s0.json ... [--json]

``configs`` writes ``replay_<layout>_s<seed>.yaml`` per layout and seed: the base training config
with ``seed_everything``, ``run_name`` (``replay-<layout>-s<seed>``) and ``network.layout`` set and
its relative paths (dataset root, replay annotations and seqmap, tracker config) made absolute,
so the copies run from any folder. Nothing else changes. With ``--score-threshold`` it also writes
``tracker_fixed.yaml``: ``--tracker`` with every class's ``score_threshold`` set to that value
(one tracker config for all runs). ``table`` reads ``segtrack eval --json`` reports, whose file
names say the layout and seed (``...<layout>-s<seed>.json``), and prints car/pedestrian
sMOTSA, MOTSA, MOTSP and IDS per run and the mean sMOTSA per layout.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from segtrack.utils.atomic import atomic_write_text  # noqa: E402

CLASSES = ("car", "pedestrian")
COLUMNS = ("sMOTSA", "MOTSA", "MOTSP", "IDS")
NAME = re.compile(r"(?P<layout>c4|fpn)-s(?P<seed>\d+)\.json$")


def _absolute(value: str, base: Path) -> str:
    path = Path(value)
    return str(path if path.is_absolute() else (base / path).resolve())


def run_config(base: dict[str, Any], base_dir: Path, layout: str, seed: int) -> dict[str, Any]:
    """The base training config for one (layout, seed), its relative paths made absolute."""
    cfg = json.loads(json.dumps(base))  # a deep copy of plain YAML data
    cfg["seed_everything"] = seed
    cfg["run_name"] = f"replay-{layout}-s{seed}"
    init = cfg["model"]["init_args"]
    init["network"]["layout"] = layout
    if "tracker_config" in init:
        init["tracker_config"] = _absolute(init["tracker_config"], base_dir)
    data = cfg["data"]["init_args"]
    data["root"] = _absolute(data["root"], base_dir)
    replay = data.get("generate_replay")
    if replay:
        for key in ("annotations_dir", "seqmap"):
            replay[key] = _absolute(replay[key], base_dir)
    return cfg


def write_configs(args: argparse.Namespace) -> int:
    try:
        base = yaml.safe_load(args.base.read_text())
        run_config(base, args.base.parent, "fpn", 0)
    except (OSError, yaml.YAMLError, KeyError, TypeError) as err:
        raise SystemExit(f"layout_study: --base {args.base}: not a training config with model.init_args.network "
                         f"and data.init_args.root ({err})") from err
    names = [f"replay_{layout}_s{seed}.yaml" for layout in args.layouts for seed in args.seeds]
    names += ["tracker_fixed.yaml"] if args.score_threshold is not None else []
    taken = [n for n in names if (args.out / n).exists()]
    if taken and not args.overwrite:
        raise SystemExit(f"layout_study: {args.out}: {', '.join(taken)} exist (pass --overwrite to replace them)")
    args.out.mkdir(parents=True, exist_ok=True)
    for layout in args.layouts:
        for seed in args.seeds:
            path = args.out / f"replay_{layout}_s{seed}.yaml"
            atomic_write_text(path, yaml.safe_dump(run_config(base, args.base.parent, layout, seed), sort_keys=False))
            print(path)
    if args.score_threshold is not None:
        tracker = yaml.safe_load(args.tracker.read_text())
        for options in tracker["classes"].values():
            options["score_threshold"] = args.score_threshold
        path = args.out / "tracker_fixed.yaml"
        atomic_write_text(path, yaml.safe_dump(tracker, sort_keys=False))
        print(path)
    return 0


def read_report(path: Path) -> tuple[str, int, dict[str, Any]]:
    match = NAME.search(path.name)
    if match is None:
        raise SystemExit(f"layout_study: {path}: the name must end in <c4|fpn>-s<seed>.json")
    try:
        report = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise SystemExit(f"layout_study: {path}: not a segtrack eval --json report ({err})") from err
    for cls in CLASSES:
        if not isinstance(report.get(cls), dict):
            raise SystemExit(f"layout_study: {path}: no {cls!r} entry (expected segtrack eval --json output)")
    return match["layout"], int(match["seed"]), report


def table(args: argparse.Namespace) -> int:
    rows = sorted((read_report(p) for p in args.reports), key=lambda r: (r[0] != "fpn", r[1]))
    runs = [{"layout": lay, "seed": seed, **{f"{c}_{k}": rep[c].get(k) for c in CLASSES for k in COLUMNS}}
            for lay, seed, rep in rows]
    means: dict[str, dict[str, float]] = {}
    for layout in sorted({r["layout"] for r in runs}, key=lambda x: x != "fpn"):
        mine = [r for r in runs if r["layout"] == layout]
        means[layout] = {c: round(sum(float(r[f"{c}_sMOTSA"]) for r in mine) / len(mine), 2) for c in CLASSES}
    if args.json:
        print(json.dumps({"runs": runs, "mean_sMOTSA": means}, indent=2))
        return 0
    print("| layout | seed | car sMOTSA | car MOTSA / MOTSP | car IDS | pedestrian sMOTSA "
          "| pedestrian MOTSA / MOTSP | pedestrian IDS |")
    print("|---|---|---|---|---|---|---|---|")

    def num(value: Any) -> str:
        return f"{float(value):.2f}" if isinstance(value, (int, float)) else "-"

    for r in runs:
        cells = []
        for c in CLASSES:
            cells += [num(r[f"{c}_sMOTSA"]), f"{num(r[f'{c}_MOTSA'])} / {num(r[f'{c}_MOTSP'])}",
                      str(r[f"{c}_IDS"]) if r[f"{c}_IDS"] is not None else "-"]
        print(f"| {r['layout']} | {r['seed']} | " + " | ".join(cells) + " |")
    for layout, m in means.items():
        print(f"| **{layout}, mean** | | **{m['car']:.2f}** | | | **{m['pedestrian']:.2f}** | | |")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    cfg = sub.add_parser("configs", help="write one training config per layout and seed")
    cfg.add_argument("--base", type=Path, default=REPO / "configs" / "replay_cpu.yaml")
    cfg.add_argument("--out", type=Path, required=True)
    cfg.add_argument("--layouts", nargs="+", default=["fpn", "c4"], choices=["fpn", "c4"])
    cfg.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    cfg.add_argument("--tracker", type=Path, default=REPO / "configs" / "tracker" / "default.yaml")
    cfg.add_argument("--score-threshold", type=float, help="also write tracker_fixed.yaml with this threshold")
    cfg.add_argument("--overwrite", action="store_true", help="replace config files of an earlier call")
    tab = sub.add_parser("table", help="the table of segtrack eval --json reports")
    tab.add_argument("reports", type=Path, nargs="+")
    tab.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.command == "configs":
        if not args.base.is_file():
            parser.error(f"--base {args.base}: file not found")
        if args.score_threshold is not None:
            if not 0.0 <= args.score_threshold <= 1.0:
                parser.error(f"--score-threshold must be in [0, 1], got {args.score_threshold}")
            if not args.tracker.is_file():
                parser.error(f"--tracker {args.tracker}: file not found")
        return write_configs(args)
    return table(args)


if __name__ == "__main__":
    raise SystemExit(main())
