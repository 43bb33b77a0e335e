"""The geometry stage of a tracking run: per frame, tracked masks in, distance, 3D position and
warnings out.

``segtrack track --geometry CALIB [--poses POSES] [--right-source PATH]`` calls it once per frame
with the tracker's output (ids, classes, full-size masks) and, with a right camera, the rectified
pair. Depth comes from stereo (:mod:`segtrack.geometry.stereo`) where the mask has valid
disparities, else from the configured monocular estimator; it is smoothed along each track. The
object's road point ``(x, camera_height, z)`` gets a velocity relative to the ego car from a
constant-velocity filter per track, and a world position when ego poses are given; the warning
rules (:mod:`segtrack.geometry.behaviour`) read the relative position and velocity.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass

import numpy as np

from segtrack.geometry.behaviour import BehaviourAnalyzer, DriverWarning, warning_events, write_warnings_json
from segtrack.geometry.calib import CameraIntrinsics
from segtrack.geometry.config import GeometryConfig
from segtrack.geometry.distance import estimate_distance
from segtrack.geometry.measure import measure_masks
from segtrack.geometry.poses import to_world
from segtrack.geometry.smoothing import TrackSmoother
from segtrack.geometry.stereo import StereoMatcher, mask_depth
from segtrack.geometry.track3d import TrackLifter, measurement_cov


@dataclass(frozen=True)
class ObjectGeometry:
    """One tracked object in one frame. Distances in metres, speeds in m/s (``closing_speed``
    positive when the gap shrinks); ``world`` is ``None`` without poses; ``source`` is
    ``"stereo"`` or the monocular estimator's name."""

    track_id: int
    class_name: str
    distance: float
    lateral: float
    reliable: bool
    source: str
    closing_speed: float
    world: tuple[float, float, float] | None
    warnings: tuple[str, ...]


class GeometryStage:
    """Geometry of one sequence's tracks; frames must come in increasing order."""

    def __init__(self, config: GeometryConfig, camera: CameraIntrinsics, poses: np.ndarray | None = None, stereo: StereoMatcher | None = None) -> None:
        self.config = config
        self.camera = camera
        self.poses = poses
        self.stereo = stereo
        if stereo is not None and camera.baseline is None:
            raise ValueError("a right camera needs the stereo baseline: the calibration has no Camera.bf")
        self.smoother = TrackSmoother(config.smoothing)
        self.lifter = TrackLifter(dataclasses.replace(config.tracking, acceleration_sigma=config.warnings.acceleration_sigma))
        self.analyzer = BehaviourAnalyzer(config.warnings)
        self.warnings: list[DriverWarning] = []
        self.closest: dict[int, float] = {}

    def process(
        self,
        frame: int,
        track_ids: list[int],
        class_names: list[str],
        masks: np.ndarray,
        left: np.ndarray | None = None,
        right: np.ndarray | None = None,
    ) -> list[ObjectGeometry]:
        """``masks``: ``bool [N, H, W]`` at the calibrated image size, disjoint, one per track."""
        masks = np.asarray(masks, dtype=bool)
        if len(track_ids) != len(masks) or len(class_names) != len(masks):
            raise ValueError(f"frame {frame}: {len(masks)} masks but {len(track_ids)} ids and {len(class_names)} classes")
        if len(masks) == 0:
            return []
        height, width = masks.shape[1:]
        if (width, height) != (self.camera.width, self.camera.height):
            raise ValueError(
                f"frame {frame}: masks are {width}x{height} but the calibration is for {self.camera.width}x{self.camera.height} images"
            )
        disparity = None
        if self.stereo is not None:
            if left is None or right is None:
                raise ValueError(f"frame {frame}: a stereo stage needs the left and right images")
            disparity = self.stereo.disparity(left, right)
        out: list[ObjectGeometry] = []
        for track_id, class_name, mask, m in zip(track_ids, class_names, masks, measure_masks(masks)):
            prior = self.config.classes.get(class_name)
            if prior is None:
                continue
            est = estimate_distance(self.config.estimator, m, self.camera, prior, self.config.camera_height)
            z, reliable, source = est.z, est.reliable, self.config.estimator
            if disparity is not None:
                stereo_z = mask_depth(disparity, mask, self.camera.fx, float(self.camera.baseline))
                if math.isfinite(stereo_z):
                    z, reliable, source = stereo_z, True, "stereo"
            if self.config.smooth:
                z, _ = self.smoother.update(track_id, frame, z, reliable)
            if not math.isfinite(z):
                continue
            x = (m.u_center - self.camera.cx) * z / self.camera.fx
            point = np.array([x, self.config.camera_height, z])
            _, velocity = self.lifter.update(frame, track_id, point, measurement_cov(point, self.config.tracking))
            found = self.analyzer.update(frame, track_id, class_name, x, z, float(velocity[0]), float(velocity[2]))
            self.warnings.extend(found)
            self.closest[track_id] = min(z, self.closest.get(track_id, math.inf))
            world = None
            if self.poses is not None:
                if frame >= len(self.poses):
                    raise ValueError(f"frame {frame}: the pose file has {len(self.poses)} poses (one per frame)")
                world = tuple(float(v) for v in to_world(point[None], self.poses[frame])[0])
            out.append(ObjectGeometry(track_id, class_name, float(z), float(x), bool(reliable), source, float(-velocity[2]), world, tuple(w.kind for w in found)))
        return out

    def summary(self) -> dict:
        """For ``summary.json``: closest distance per track and warning event counts per kind."""
        events = warning_events(self.warnings, self.config.warnings.merge_gap)
        counts: dict[str, int] = {}
        for (_, kind), runs in events.items():
            counts[kind] = counts.get(kind, 0) + len(runs)
        return {
            "closest_distance": {str(tid): round(z, 2) for tid, z in sorted(self.closest.items())},
            "warning_events": dict(sorted(counts.items())),
        }

    def write_warnings(self, path: str | os.PathLike, sequence: str) -> None:
        write_warnings_json(path, sequence, self.warnings, self.config.warnings)
