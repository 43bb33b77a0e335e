"""Behaviour of tracked objects and driver warnings (the rules of "Vehicle Detection, Tracking and
Behavior Analysis with Enhancing Depth Information", chapter 5, on metric positions).

Per track and frame the inputs are the object's lateral offset ``x`` and depth ``z`` in the
camera frame (metres) and its velocity relative to the ego car (``vx``, ``vz``, m/s, from a 3D
filter). The ego lane is the corridor ``|x| < lane_half_width`` ahead of the camera; the warning
region of interest (the seed's WROI, the ego lane's drivable area) is that corridor up to
``roi_depth``. Warning kinds:

- ``deceleration`` (the seed's case 1): a car in the ego lane, within ``lead_depth``, whose
  distance decreased in each of the last ``decel_frames`` frames, by ``decel_min_drop`` metres
  in all;
- ``lane_change`` (case 2): a car outside the ego lane whose position predicted
  ``prediction_horizon`` seconds ahead lies in it, within ``roi_depth``;
- ``ttc``: an object in the ego lane closing in with time to collision ``z / -vz`` below
  ``ttc_threshold`` seconds (closing speed at least ``min_closing_speed``);
- ``roi_entry``: an object (car or pedestrian) inside the region of interest that was outside it
  at its previous observation.

The velocities come from a constant-velocity filter per track whose white-noise acceleration is
``acceleration_sigma`` (smoother than the 3D tracker's: a warning needs a steady trend, not a
quick response). Relative speed (``-vz``, positive when closing), TTC and lateral offset are reported with every
warning. A warning *event* is a run of frames of one track and kind with gaps of at most
``merge_gap`` frames.
"""

from __future__ import annotations

import json
import math
import os
from collections import deque
from dataclasses import asdict, dataclass, field

from segtrack.utils.atomic import atomic_open

KINDS = ("deceleration", "lane_change", "ttc", "roi_entry")


@dataclass(frozen=True)
class WarningConfig:
    lane_half_width: float = 1.75
    roi_depth: float = 20.0
    lead_depth: float = 40.0
    decel_frames: int = 3
    decel_min_drop: float = 0.3
    prediction_horizon: float = 0.5
    ttc_threshold: float = 2.5
    min_closing_speed: float = 0.5
    merge_gap: int = 2
    acceleration_sigma: float = 1.0


@dataclass(frozen=True)
class DriverWarning:
    frame: int
    track_id: int
    kind: str
    class_name: str
    distance: float
    lateral: float
    closing_speed: float
    ttc: float | None


@dataclass
class _History:
    depths: deque = field(default_factory=deque)
    last_frame: int = -10
    in_roi: bool = False


class BehaviourAnalyzer:
    """Applies the warning rules frame by frame; one instance per sequence."""

    def __init__(self, config: WarningConfig) -> None:
        self.config = config
        self.history: dict[int, _History] = {}

    def update(self, frame: int, track_id: int, class_name: str, x: float, z: float, vx: float, vz: float) -> list[DriverWarning]:
        cfg = self.config
        if not (math.isfinite(x) and math.isfinite(z)):
            return []
        hist = self.history.setdefault(track_id, _History(deque(maxlen=cfg.decel_frames + 1)))
        if frame - hist.last_frame > 1:
            hist.depths.clear()  # a gap breaks the run of consecutive frames
        hist.depths.append(z)
        in_lane = abs(x) < cfg.lane_half_width and z > 0
        in_roi = in_lane and z < cfg.roi_depth
        closing = -vz if math.isfinite(vz) else 0.0
        ttc = z / closing if closing >= cfg.min_closing_speed else None
        kinds: list[str] = []
        if class_name == "car" and in_lane and z < cfg.lead_depth and len(hist.depths) == cfg.decel_frames + 1:
            d = list(hist.depths)
            if all(b < a for a, b in zip(d, d[1:])) and d[0] - d[-1] >= cfg.decel_min_drop:
                kinds.append("deceleration")
        if class_name == "car" and not in_lane and 0 < z < cfg.roi_depth and math.isfinite(vx):
            if abs(x + vx * cfg.prediction_horizon) < cfg.lane_half_width:
                kinds.append("lane_change")
        if in_lane and ttc is not None and ttc < cfg.ttc_threshold:
            kinds.append("ttc")
        if in_roi and not hist.in_roi and hist.last_frame >= 0:
            kinds.append("roi_entry")
        hist.in_roi = in_roi
        hist.last_frame = frame
        return [DriverWarning(frame, track_id, k, class_name, z, x, closing, ttc) for k in kinds]


def warning_events(warnings: list[DriverWarning], merge_gap: int) -> dict[tuple[int, str], list[tuple[int, int]]]:
    """``(track_id, kind) -> [(first_frame, last_frame), ...]``: runs of warnings, gaps of up to
    ``merge_gap`` frames merged."""
    frames: dict[tuple[int, str], list[int]] = {}
    for w in warnings:
        frames.setdefault((w.track_id, w.kind), []).append(w.frame)
    events: dict[tuple[int, str], list[tuple[int, int]]] = {}
    for key, fs in frames.items():
        fs = sorted(set(fs))
        runs = [[fs[0], fs[0]]]
        for f in fs[1:]:
            if f - runs[-1][1] <= merge_gap + 1:
                runs[-1][1] = f
            else:
                runs.append([f, f])
        events[key] = [(a, b) for a, b in runs]
    return events


def write_warnings_json(path: str | os.PathLike, sequence: str, warnings: list[DriverWarning], config: WarningConfig) -> None:
    """``warnings.json`` of one sequence: every warning by frame, and the events."""
    events = warning_events(warnings, config.merge_gap)
    payload = {
        "sequence": sequence,
        "config": asdict(config),
        "warnings": [asdict(w) for w in sorted(warnings, key=lambda w: (w.frame, w.track_id, w.kind))],
        "events": [
            {"track_id": tid, "kind": kind, "first_frame": a, "last_frame": b}
            for (tid, kind), runs in sorted(events.items())
            for a, b in runs
        ],
    }
    with atomic_open(path, "w") as handle:
        json.dump(payload, handle, indent=1)
        handle.write("\n")
