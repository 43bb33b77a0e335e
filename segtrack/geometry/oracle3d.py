"""3D tracking on the KITTI 3D labels with seeded noise: the tracker alone, without images.

Every Car and Pedestrian label of a frame (KITTI MOTS's two classes) becomes a 3D detection at
its box's bottom centre, then noise of level ``n`` is applied (``n = 0``: exact detections):

- dropped with probability ``drop * n``;
- moved by Gaussian noise shaped like monocular error, spread ``n * (0.2 m + 0.05 * range)``
  along the viewing ray and ``n * (0.2 m + 0.01 * range)`` across it;
- ``Poisson(fp * n)`` false detections per frame, uniform over the image width and 5-50 m deep
  on the road, 70 % cars.

The noise draws come from ``seed``, the sequence and the level alone, so every tracker option
sees the same detections. With ego-motion compensation the tracker runs in world coordinates
(poses), without it in each frame's camera coordinates; tracks are scored in camera coordinates
against the labels (CLEAR-MOT at 2 m, HOTA; :mod:`segtrack.geometry.mot3d`), and fps counts only
:meth:`Tracker3D.update` calls.
"""

from __future__ import annotations

import dataclasses
import time
import zlib
from dataclasses import dataclass

import numpy as np

from segtrack.geometry.calib import CameraIntrinsics
from segtrack.geometry.labels import Label3D
from segtrack.geometry.mot3d import Sequence3D, score_sequences
from segtrack.geometry.poses import to_camera, to_world
from segtrack.geometry.track3d import Detection3D, Track3DConfig, Tracker3D, measurement_cov

CLASS_OF_TYPE = {"Car": "car", "Pedestrian": "pedestrian"}
CLASSES = ("car", "pedestrian")


@dataclass(frozen=True)
class OracleNoise:
    drop: float = 0.1
    fp: float = 1.0
    base: float = 0.2
    along_ray: float = 0.05
    across_ray: float = 0.01


@dataclass(frozen=True)
class TrackerOption:
    """One compared tracker: its config and whether it runs in world coordinates."""

    config: Track3DConfig
    ego_motion: bool


def default_options(base: Track3DConfig) -> dict[str, TrackerOption]:
    r = dataclasses.replace
    return {
        "kalman": TrackerOption(r(base, filter="kalman"), True),
        "kalman_no_ego": TrackerOption(r(base, filter="kalman"), False),
        "particle": TrackerOption(r(base, filter="particle"), True),
        "particle_no_ego": TrackerOption(r(base, filter="particle"), False),
    }


def noisy_detections(
    name: str, labels: dict[tuple[int, int], Label3D], camera: CameraIntrinsics, num_frames: int, level: float, noise: OracleNoise, seed: int
) -> list[list[tuple[str, np.ndarray]]]:
    """Per frame, ``(class_name, camera point)`` detections (see the module docstring)."""
    rng = np.random.default_rng([seed, zlib.crc32(name.encode()), int(round(level * 1000))])
    by_frame: dict[int, list[Label3D]] = {}
    for (frame, _), label in sorted(labels.items()):
        if label.type in CLASS_OF_TYPE:
            by_frame.setdefault(frame, []).append(label)
    shape = Track3DConfig(noise_base=noise.base * level, noise_along_ray=noise.along_ray * level, noise_across_ray=noise.across_ray * level)
    frames: list[list[tuple[str, np.ndarray]]] = []
    for t in range(num_frames):
        dets: list[tuple[str, np.ndarray]] = []
        for label in by_frame.get(t, []):
            point = np.array(label.location, dtype=np.float64)
            if rng.random() < noise.drop * level:
                continue
            if level > 0:
                point = rng.multivariate_normal(point, measurement_cov(point, shape))
            dets.append((CLASS_OF_TYPE[label.type], point))
        for _ in range(int(rng.poisson(noise.fp * level)) if level > 0 else 0):
            z = rng.uniform(5.0, 50.0)
            x = (rng.uniform(0, camera.width) - camera.cx) * z / camera.fx
            dets.append(("car" if rng.random() < 0.7 else "pedestrian", np.array([x, 1.65, z])))
        frames.append(dets)
    return frames


def run_option(
    option: TrackerOption, detections: list[list[tuple[str, np.ndarray]]], poses: np.ndarray
) -> tuple[dict[int, list[tuple[int, str, np.ndarray]]], float]:
    """Tracks per frame (camera coordinates) and the seconds spent in ``Tracker3D.update``."""
    tracker = Tracker3D(option.config)
    out: dict[int, list[tuple[int, str, np.ndarray]]] = {}
    elapsed = 0.0
    for t, dets in enumerate(detections):
        pose = poses[t]
        batch = []
        for class_name, point in dets:
            cov = measurement_cov(point, option.config, pose[:3, :3] if option.ego_motion else None)
            position = to_world(point[None], pose)[0] if option.ego_motion else point
            batch.append(Detection3D(position, cov, class_name, float(np.linalg.norm(point))))
        start = time.perf_counter()
        tracks = tracker.update(t, batch)
        elapsed += time.perf_counter() - start
        out[t] = [
            (tr.track_id, tr.class_name, to_camera(tr.position[None], pose)[0] if option.ego_motion else tr.position) for tr in tracks
        ]
    return out, elapsed


def ground_truth_sequences(name: str, labels: dict[tuple[int, int], Label3D], num_frames: int) -> dict[str, Sequence3D]:
    seqs = {c: Sequence3D(name, c, num_frames) for c in CLASSES}
    for (frame, track_id), label in sorted(labels.items()):
        if label.type in CLASS_OF_TYPE and frame < num_frames:
            seqs[CLASS_OF_TYPE[label.type]].add_gt(frame, track_id, np.array(label.location))
    return seqs


def score_option(per_sequence: list[tuple[dict[str, Sequence3D], dict[int, list]]], seconds: float, frames: int) -> dict:
    """The report entry of one option at one noise level."""
    entry: dict = {}
    for class_name in CLASSES:
        seqs = []
        for gt, tracks in per_sequence:
            seq = gt[class_name]
            scored = Sequence3D(seq.name, class_name, seq.num_timesteps)
            scored.gt = seq.gt
            for t, outs in tracks.items():
                for track_id, cls, position in outs:
                    if cls == class_name:
                        scored.add_track(t, track_id, position)
            seqs.append(scored)
        s = score_sequences(seqs)
        entry[f"MOTA_{class_name}"] = round(s["MOTA"], 4)
        entry[f"IDS_{class_name}"] = s["IDS"]
        entry[f"HOTA_{class_name}"] = round(s["HOTA"], 4)
        entry[f"AssA_{class_name}"] = round(s["AssA"], 4)
        entry[f"MOTP_m_{class_name}"] = round(s["MOTP_m"], 3)
    entry["fps"] = round(frames / max(seconds, 1e-9), 1)
    return entry
