"""Scores of the classic fixed-camera tracker on a labelled dataset split, beside a reference run.

    python bench/classic_eval.py --root DATA --seqmap DATA/seqmaps/val.seqmap [--reference metrics.json]
        [--set tracker.association=jpda --set tracker.mean_shift=false ...] [--variants] [--json]

Runs :func:`segtrack.classic.track_classic_source` (no video) into a temporary folder, scores it
with :func:`segtrack.metrics.evaluate_dirs` (the numbers of ``segtrack eval``) and prints car and
pedestrian sMOTSA, MOTSA, MOTSP, IDS and HOTA. ``--variants`` runs the four association x mean
shift combinations; ``--reference`` adds the rows of a ``segtrack eval --json`` file (e.g. the
demo network's ``metrics.json``). ``--set section.key=value`` overrides the YAML config.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import yaml

from segtrack.classic import ClassicConfig, track_classic_source
from segtrack.metrics import evaluate_dirs

KEYS = ("sMOTSA", "MOTSA", "MOTSP", "IDS", "HOTA")
VARIANTS = {
    "hungarian": {"tracker": {"association": "hungarian", "mean_shift": False}},
    "hungarian + mean shift": {"tracker": {"association": "hungarian", "mean_shift": True}},
    "jpda": {"tracker": {"association": "jpda", "mean_shift": False}},
    "jpda + mean shift": {"tracker": {"association": "jpda", "mean_shift": True}},
}


def merged(base: dict, extra: dict) -> dict:
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in base.items()}
    for section, values in extra.items():
        out.setdefault(section, {}).update(values)
    return out


def score(root: str, seqmap: str, config: dict) -> tuple[dict, float]:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        started = time.perf_counter()
        summary = track_classic_source(root, out, ClassicConfig.from_dict(config), write_video=False, seqmap=seqmap, progress=False)
        seconds = time.perf_counter() - started
        report = evaluate_dirs(root, out, seqmap)
    return report, summary["frames"] / seconds


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", required=True)
    parser.add_argument("--seqmap", required=True)
    parser.add_argument("--config", default=None, help="classic YAML (default: the built-in defaults)")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    parser.add_argument("--variants", action="store_true")
    parser.add_argument("--reference", default=None, help="a segtrack eval --json file to print beside")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    base = yaml.safe_load(Path(args.config).read_text()) if args.config else {}
    base = base or {}
    for item in args.set:
        key, _, value = item.partition("=")
        section, _, name = key.partition(".")
        if not name or not _:
            parser.error(f"--set {item}: expected SECTION.KEY=VALUE")
        base = merged(base, {section: {name: yaml.safe_load(value)}})
    runs = {name: merged(base, extra) for name, extra in VARIANTS.items()} if args.variants else {"classic": base}
    rows = {}
    if args.reference:
        try:
            ref = json.loads(Path(args.reference).read_text())
            rows["reference"] = {c: {k: ref[c][k] for k in KEYS} for c in ("car", "pedestrian")}
        except (OSError, ValueError, KeyError, TypeError) as err:
            parser.error(f"--reference {args.reference}: expected a `segtrack eval --json` report with car and "
                         f"pedestrian {', '.join(KEYS)} ({type(err).__name__}: {err})")
    for name, config in runs.items():
        report, fps = score(args.root, args.seqmap, config)
        rows[name] = {c: {k: report[c][k] for k in KEYS} for c in ("car", "pedestrian")}
        rows[name]["fps"] = fps
    if args.json:
        json.dump(rows, sys.stdout, indent=2)
        print()
        return 0
    print(f"{'run':<24} " + " ".join(f"car {k:>6}" for k in KEYS) + "  " + " ".join(f"ped {k:>6}" for k in KEYS) + "    fps")
    for name, row in rows.items():
        cells = [f"{row[c][k]:10.2f}" for c in ("car", "pedestrian") for k in KEYS]
        print(f"{name:<24} " + " ".join(cells[:5]) + "  " + " ".join(cells[5:]) + f" {row.get('fps', float('nan')):6.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
