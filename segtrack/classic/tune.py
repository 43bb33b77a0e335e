"""Pick the classic tracker's main knobs on labelled sequences (``segtrack tune --method classic``).

Coordinate ascent: each knob of the grid in turn, every value is scored with the others at their
current best (the numbers of ``segtrack eval``, see :func:`score_config`), and a value is kept
only when it beats the current score strictly. The objective is the mean of car and pedestrian
sMOTSA. Tune on training sequences and report on held-out ones: on the procedural clips the
differences between neighbouring values are often within what a few sequences can resolve.
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from segtrack.classic.config import ClassicConfig, ClassicConfigError

#: The knobs swept by default and their candidate values (the defaults are among them).
DEFAULT_GRID: dict[str, list[Any]] = {
    "background.var_threshold": [6.0, 9.0, 16.0],
    "blobs.close_size": [3, 5, 7],
    "blobs.min_area": [20, 40, 80],
    "split.min_separation": [3.5, 4.5, 6.0],
    "split.min_speed_difference": [0.5, 1.0, 1.5],
    "tracker.association": ["jpda", "hungarian"],
    "tracker.mean_shift": [True, False],
    "tracker.n_init": [1, 2, 3],
    "classify.pedestrian_min_elongation": [1.3, 1.6, 2.0],
    "tracker.merge_overlap": [0.2, 0.3, 0.5],
}


@dataclass
class SweepResult:
    """The chosen config (as a dict of sections), its objective, and every trial in order."""

    config: dict[str, dict[str, Any]]
    objective: float
    start: float
    trials: list[dict[str, Any]] = field(default_factory=list)
    frames: int = 0
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {"config": self.config, "objective": self.objective, "start": self.start, "trials": self.trials,
                "frames": self.frames, "seconds": self.seconds}


def with_value(config: Mapping[str, Any], key: str, value: Any) -> dict[str, dict[str, Any]]:
    """A copy of ``config`` (sections of keys) with ``key`` (``section.name``) set to ``value``."""
    section, _, name = key.partition(".")
    if not name:
        raise ValueError(f"{key}: expected SECTION.KEY")
    out = {s: dict(v) for s, v in config.items()}
    out.setdefault(section, {})[name] = value
    return out


def objective(report: Mapping[str, Any]) -> float:
    """Mean of car and pedestrian sMOTSA of a ``segtrack eval`` report."""
    return 0.5 * (float(report["car"]["sMOTSA"]) + float(report["pedestrian"]["sMOTSA"]))


def score_config(root: str | os.PathLike, seqmap: str | os.PathLike | None, config: Mapping[str, Any],
                 max_frames: int | None = None) -> tuple[dict, int]:
    """Track ``root``'s sequences (``seqmap``) with ``config`` into a temporary folder and score them.

    Returns the ``segtrack eval`` report and the number of frames tracked.
    """
    from segtrack.classic.runner import track_classic_source
    from segtrack.metrics import evaluate_dirs

    with tempfile.TemporaryDirectory(prefix="segtrack-classic-tune-") as tmp:
        out = Path(tmp) / "run"
        summary = track_classic_source(root, out, ClassicConfig.from_dict(config), write_video=False, seqmap=seqmap,
                                       progress=False, max_frames=max_frames)
        # Without a seqmap: the runner's run.seqmap (every sequence it tracked, its frames).
        scored = out / "run.seqmap" if seqmap is None else seqmap
        # With --max-frames only the frames tracked are scored (else the rest would count as misses).
        report = evaluate_dirs(root, out, scored, frames="all" if max_frames is None else "seqmap")
    return report, int(summary["frames"])


def check_grid(grid: Mapping[str, Sequence[Any]], base: Mapping[str, Any]) -> None:
    """Every key and value of ``grid`` must make a valid config on top of ``base``; else ``ClassicConfigError``."""
    for key, values in grid.items():
        if not values:
            raise ClassicConfigError(None, key, "no candidate values")
        for value in values:
            ClassicConfig.from_dict(with_value(base, key, value), where="--grid")


def sweep(root: str | os.PathLike, seqmap: str | os.PathLike | None, base: Mapping[str, Any] | None = None,
          grid: Mapping[str, Sequence[Any]] | None = None, max_frames: int | None = None,
          log: Any = None) -> SweepResult:
    """Coordinate ascent over ``grid`` (default :data:`DEFAULT_GRID`) from ``base`` (a config dict).

    ``log``, when given, is called with one line per trial.
    """
    config = {s: dict(v) for s, v in (base or {}).items()}
    grid = dict(DEFAULT_GRID if grid is None else grid)
    check_grid(grid, config)
    started = time.perf_counter()
    report, frames = score_config(root, seqmap, config, max_frames)
    best = start = objective(report)
    trials = [{"trial": "start", "objective": best, "car": report["car"]["sMOTSA"], "pedestrian": report["pedestrian"]["sMOTSA"]}]
    if log:
        log(f"start: mean sMOTSA {best:.2f} (car {report['car']['sMOTSA']:.2f}, pedestrian {report['pedestrian']['sMOTSA']:.2f})")
    total = frames
    for key, values in grid.items():
        chosen = None
        for value in values:
            candidate = with_value(config, key, value)
            report, frames = score_config(root, seqmap, candidate, max_frames)
            total += frames
            value_score = objective(report)
            trials.append({"trial": f"{key}={value}", "objective": value_score,
                           "car": report["car"]["sMOTSA"], "pedestrian": report["pedestrian"]["sMOTSA"]})
            if log:
                log(f"{key}={value}: mean sMOTSA {value_score:.2f} (car {report['car']['sMOTSA']:.2f}, "
                    f"pedestrian {report['pedestrian']['sMOTSA']:.2f})")
            if value_score > best:
                best, chosen = value_score, candidate
        if chosen is not None:
            config = chosen
    return SweepResult(config=config, objective=best, start=start, trials=trials, frames=total,
                       seconds=time.perf_counter() - started)
