"""``segtrack geometry eval``: the reports on a real sequence, warnings.json, and input errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from segtrack.cli import main

from conftest import KITTI_MOTS, SHARED_DATA

TRACKING = SHARED_DATA / "kitti_tracking"


@pytest.fixture(scope="module")
def data() -> tuple[Path, Path]:
    if not (KITTI_MOTS / "instances_txt").is_dir() or not (TRACKING / "calib").is_dir():
        pytest.skip(f"KITTI MOTS / tracking data not found under {SHARED_DATA} (set SEGTRACK_SHARED_DATA)")
    return KITTI_MOTS, TRACKING


def test_eval_all_json_and_warnings_file(data: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mots, tracking = data
    argv = ["geometry", "eval", "--annotations", str(mots), "--kitti-tracking", str(tracking), "--sequences", "0014"]
    assert main(argv + ["--task", "all", "--noise", "0", "--json", "--out", str(tmp_path)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report) == {"distance", "tracking", "warnings"}
    assert report["distance"]["default"] == "fused_smoothed"
    assert report["distance"]["estimators"]["fused"]["car"]["count"] == 320
    assert set(report["tracking"]["options"]) == {"kalman", "kalman_no_ego", "particle", "particle_no_ego"}
    assert set(report["tracking"]["options"]["kalman"]["0.0"]) >= {"MOTA_car", "MOTA_pedestrian", "IDS_car", "IDS_pedestrian", "fps"}
    assert set(report["warnings"]) == {"deceleration", "lane_change", "ttc", "roi_entry"}
    written = json.loads((tmp_path / "0014" / "warnings.json").read_text())
    assert written["sequence"] == "0014"
    assert len(written["events"]) == sum(e["estimated_events"] for e in report["warnings"].values())


def test_eval_errors_name_the_input(data: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mots, tracking = data
    base = ["geometry", "eval", "--annotations", str(mots), "--sequences", "0014"]
    assert main(base + ["--kitti-tracking", str(tmp_path)]) == 2
    assert f"{tmp_path}/calib/0014.yaml: calibration file not found" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("tracking: {filter: lidar}\n")
    assert main(base + ["--kitti-tracking", str(tracking), "--config", str(bad)]) == 2
    assert "bad.yaml: tracking: filter: expected one of kalman, particle, got 'lidar'" in capsys.readouterr().err
    assert main(["geometry", "eval", "--annotations", str(mots), "--kitti-tracking", str(tracking)]) == 2
    assert "exactly one of --seqmap FILE or --sequences" in capsys.readouterr().err
