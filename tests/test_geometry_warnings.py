"""Warning rules on synthetic tracks with exact answers, events, warnings.json, and real labels."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from segtrack.geometry.behaviour import BehaviourAnalyzer, DriverWarning, WarningConfig, warning_events, write_warnings_json
from segtrack.geometry.behaviour_eval import score_warnings
from segtrack.geometry.config import GeometryConfig
from segtrack.geometry.evaluate import evaluate_distances

from conftest import KITTI_MOTS, SHARED_DATA

CFG = WarningConfig()


def _kinds(out: list[DriverWarning]) -> set[str]:
    return {w.kind for w in out}


def test_lead_car_deceleration_and_ttc() -> None:
    analyzer = BehaviourAnalyzer(CFG)
    # A car 15 m ahead in the ego lane; from frame 2 on the gap shrinks by 0.4 m a frame (4 m/s).
    depths = [15.0, 15.0, 14.6, 14.2, 13.8, 13.4]
    kinds = [_kinds(analyzer.update(t, 1, "car", 0.2, z, 0.0, -4.0 if t >= 2 else 0.0)) for t, z in enumerate(depths)]
    # Three consecutive decreases (frames 2, 3, 4) total 1.2 m >= 0.3 m: warned at frame 4 first.
    assert ["deceleration" in k for k in kinds] == [False, False, False, False, True, True]
    # TTC = 13.4 / 4 = 3.35 s > 2.5 s: no TTC warning yet; at 9.6 m it is 2.4 s.
    assert not any("ttc" in k for k in kinds)
    (ttc,) = [w for w in analyzer.update(6, 1, "car", 0.2, 9.6, 0.0, -4.0) if w.kind == "ttc"]
    assert ttc.ttc == pytest.approx(2.4) and ttc.closing_speed == 4.0 and ttc.distance == 9.6
    # Pedestrians never raise deceleration warnings; a gap of frames restarts the count.
    ped = BehaviourAnalyzer(CFG)
    assert not any("deceleration" in _kinds(ped.update(t, 2, "pedestrian", 0.0, 15.0 - t, 0.0, 0.0)) for t in range(6))
    gap = BehaviourAnalyzer(CFG)
    for t in (0, 1, 3, 4):
        out = gap.update(t, 1, "car", 0.0, 20.0 - t, 0.0, 0.0)
    assert "deceleration" not in _kinds(out)


def test_lane_change_and_roi_entry() -> None:
    analyzer = BehaviourAnalyzer(CFG)
    # A car in the next lane (x = 3.5 m) drifting left at 2 m/s: its position 0.5 s ahead, x - 1,
    # enters the ego lane (|x| < 1.75) once x < 2.75.
    xs = [3.5, 3.3, 3.1, 2.9, 2.7, 2.5, 2.3, 2.1, 1.9, 1.7]
    out = [analyzer.update(t, 5, "car", x, 15.0, -2.0, 0.0) for t, x in enumerate(xs)]
    assert ["lane_change" in _kinds(o) for o in out] == [False] * 4 + [True] * 5 + [False]
    # At x = 1.7 it is inside the region of interest (15 m < 20 m), having been outside before.
    assert _kinds(out[-1]) == {"roi_entry"}
    # An object first seen inside the region has not entered it.
    assert "roi_entry" not in _kinds(BehaviourAnalyzer(CFG).update(0, 9, "pedestrian", 0.0, 10.0, 0.0, 0.0))


def test_events_merge_small_gaps_and_json(tmp_path: Path) -> None:
    frames = [3, 4, 5, 8, 20]
    warnings = [DriverWarning(f, 1, "ttc", "car", 10.0, 0.0, 5.0, 2.0) for f in frames]
    assert warning_events(warnings, merge_gap=2) == {(1, "ttc"): [(3, 8), (20, 20)]}
    assert warning_events(warnings, merge_gap=1) == {(1, "ttc"): [(3, 5), (8, 8), (20, 20)]}
    path = tmp_path / "seq" / "warnings.json"
    write_warnings_json(path, "0001", warnings, CFG)
    data = json.loads(path.read_text())
    assert data["sequence"] == "0001" and len(data["warnings"]) == 5
    assert data["events"] == [{"track_id": 1, "kind": "ttc", "first_frame": 3, "last_frame": 8}, {"track_id": 1, "kind": "ttc", "first_frame": 20, "last_frame": 20}]
    assert data["config"]["ttc_threshold"] == 2.5


def test_warnings_on_real_sequence() -> None:
    if not (KITTI_MOTS / "instances_txt").is_dir() or not (SHARED_DATA / "kitti_tracking" / "calib").is_dir():
        pytest.skip(f"KITTI MOTS / tracking data not found under {SHARED_DATA} (set SEGTRACK_SHARED_DATA)")
    config = GeometryConfig()
    _, records = evaluate_distances(KITTI_MOTS, SHARED_DATA / "kitti_tracking", ["0014"], config)
    report = score_warnings(records, config)
    assert set(report) == {"deceleration", "lane_change", "ttc", "roi_entry"}
    for entry in report.values():
        assert set(entry) == {"precision", "recall", "events", "estimated_events"}
    # Label-driven warnings on the labels themselves are perfect: scoring the truth against itself.
    exact = [r.__class__(**{**r.__dict__, "estimates": {k: r.true_z for k in r.estimates}, "lateral_per_depth": r.true_x / r.true_z}) for r in records]
    self_report = score_warnings(exact, config)
    assert any(e["events"] > 0 for e in self_report.values())
    for e in self_report.values():
        if e["events"]:
            assert e["recall"] == 1.0 and e["precision"] == 1.0
