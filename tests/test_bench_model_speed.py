"""bench/model_speed.py's end-to-end part at a tiny size: keys, the speed-up is the ratio of the
two totals, each configuration streams with its shipped overlap, and the default workload is
the configs' shipped test-time counts."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from bench_module import load_bench

REPO = Path(__file__).resolve().parents[1]


model_speed = load_bench("model_speed")
TINY = ["--no-table", "--no-export", "--e2e-height", "64", "--e2e-width", "128", "--e2e-window", "2",
        "--e2e-rois", "4", "--e2e-detections", "4"]


def test_end_to_end_per_config_and_speedup(car_video: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert model_speed.main([*TINY, "--video", str(car_video), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    ms = result["end_to_end_ms_per_frame"]
    assert list(ms) == ["cfg1", "cfg9"]
    for name, value in ms.items():
        assert math.isfinite(value) and value > 0.0, name
        assert value == pytest.approx(result["end_to_end"]["total_ms_per_frame"][name], abs=0.05)
    speedup = result["end_to_end_speedup_cfg9_over_cfg1"]
    totals = result["end_to_end"]["total_ms_per_frame"]
    assert speedup == pytest.approx(totals["cfg1"] / totals["cfg9"], rel=1e-3)
    e2e = result["end_to_end"]
    assert e2e["input"] == [2, 64, 128] and (e2e["rois"], e2e["detections"]) == (4, 4)
    # shipped streaming: cfg1's 3D convs emit max(1, 2 - 4) = 1 frame of 2; cfg9 (no overlap) both
    assert e2e["windows"]["cfg1"]["keep"] == 1 and e2e["windows"]["cfg9"]["keep"] == 2
    assert "configs" not in result  # --no-table


def test_default_workload_is_the_shipped_test_time_counts(car_video: Path) -> None:
    # 1,000 proposals (rpn_post_nms_top_n_test) cannot yield 2,001 detections: refused before any work
    with pytest.raises(SystemExit, match="2001 detections cannot come from 1000 RoIs"):
        model_speed.main(["--no-table", "--no-export", "--e2e-detections", "2001", "--video", str(car_video)])


def test_unknown_end_to_end_config_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        model_speed.main(["--e2e-configs", "cfg10"])
    assert exc.value.code == 2
    assert "--e2e-configs: unknown configurations ['cfg10']" in capsys.readouterr().err
