"""bench/train_step.py runs every variant end to end (one short block each) and reports ratios."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "bench" / "train_step.py"


def test_train_step_bench_runs_every_variant_and_reports_ratios_to_the_baseline() -> None:
    done = subprocess.run([sys.executable, str(BENCH), "--steps", "1", "--repeats", "1", "--json"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads(done.stdout[done.stdout.index("{"):])
    variants = ["baseline", "+separable_roi_align", "+pono_mean_of_squares", "+skip_empty_ignore", "+fused_adam",
                "+channels_last", "+box_head_256"]
    assert [k for k in report if k != "threads"] == variants
    assert report["baseline"]["speedup_vs_baseline"] == 1.0
    for name in variants:
        assert report[name]["s_per_step"] > 0
        ratio = report["baseline"]["s_per_step"] / report[name]["s_per_step"]
        assert abs(report[name]["speedup_vs_baseline"] - ratio) < 0.01
