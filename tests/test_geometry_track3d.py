"""3D tracker: constant-velocity targets with exact answers, births and deaths, the 3D metrics, real labels."""

from __future__ import annotations

import numpy as np
import pytest

from segtrack.geometry.mot3d import Sequence3D, score_sequences
from segtrack.geometry.motion3d import KalmanMotion, ParticleMotion
from segtrack.geometry.sequence import load_sequence_geometry
from segtrack.geometry.oracle3d import OracleNoise, default_options, ground_truth_sequences, noisy_detections, run_option, score_option
from segtrack.geometry.track3d import Detection3D, Track3DConfig, Tracker3D, TrackLifter

from conftest import SHARED_DATA

COV = 0.01 * np.eye(3)


def _det(position: list[float], class_name: str = "car") -> Detection3D:
    p = np.array(position, dtype=np.float64)
    return Detection3D(p, COV, class_name, float(np.linalg.norm(p)))


def test_kalman_recovers_constant_velocity_exactly() -> None:
    motion = KalmanMotion(acceleration_sigma=1.0)
    velocity = np.array([1.0, 0.0, -8.0])
    state = motion.initiate(np.array([2.0, 1.65, 40.0]), COV)
    for t in range(1, 60):
        state = motion.predict(state, 0.1)
        state = motion.update(state, np.array([2.0, 1.65, 40.0]) + 0.1 * t * velocity, COV)
    np.testing.assert_allclose(motion.velocity(state), velocity, atol=1e-3)
    np.testing.assert_allclose(motion.position(state), np.array([2.0, 1.65, 40.0]) + 5.9 * velocity, atol=1e-4)
    # Prediction alone moves the state by velocity * dt.
    ahead = motion.predict(state, 1.0)
    np.testing.assert_allclose(motion.position(ahead), motion.position(state) + velocity, atol=1e-3)


def test_particle_filter_follows_constant_velocity_and_is_seeded() -> None:
    velocity = np.array([0.0, 0.0, -5.0])
    runs = []
    for _ in range(2):
        motion = ParticleMotion(acceleration_sigma=1.0, num_particles=300, seed=3)
        state = motion.initiate(np.array([0.0, 1.65, 30.0]), COV)
        for t in range(1, 40):
            state = motion.predict(state, 0.1)
            state = motion.update(state, np.array([0.0, 1.65, 30.0]) + 0.1 * t * velocity, COV)
        runs.append((motion.position(state), motion.velocity(state)))
    np.testing.assert_allclose(runs[0][0], [0.0, 1.65, 30.0 - 19.5], atol=0.15)
    np.testing.assert_allclose(runs[0][1], velocity, atol=1.0)
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    with pytest.raises(ValueError, match="num_particles: expected at least 2"):
        ParticleMotion(1.0, 1, 0)


@pytest.mark.parametrize("filter_name", ["kalman", "particle"])
def test_tracker_keeps_ids_births_and_deaths(filter_name: str) -> None:
    tracker = Tracker3D(Track3DConfig(filter=filter_name, min_hits=3, max_age=2))
    outputs = []
    for t in range(12):
        dets = [_det([-2.0 + 0.3 * t, 1.65, 20.0]), _det([2.0 - 0.3 * t, 1.65, 21.0])]  # cross at t ~ 6.7
        if t >= 5:
            dets.append(_det([0.0, 1.7, 8.0], "pedestrian"))
        outputs.append({o.track_id: o for o in tracker.update(t, dets)})
    # Two cars reported from frame 0 (the first min_hits frames report at once), ids kept through the crossing.
    assert set(outputs[0]) == {1, 2} and set(outputs[11]) >= {1, 2}
    assert outputs[11][1].position[0] > 1.0 and outputs[11][2].position[0] < -1.0
    # The pedestrian is born at frame 5 (id 3) and reported from its third match on.
    assert 3 not in outputs[5] and 3 not in outputs[6] and outputs[7][3].class_name == "pedestrian"
    # Unmatched for more than max_age frames, a track dies; a detection there then starts a new id.
    for t in range(12, 15):
        tracker.update(t, [_det([-2.0 + 0.3 * t, 1.65, 20.0]), _det([2.0 - 0.3 * t, 1.65, 21.0])])
    assert all(track.class_name == "car" for track in tracker.tracks)
    tracker.update(15, [_det([0.0, 1.7, 8.0], "pedestrian")])
    assert max(track.track_id for track in tracker.tracks) == 4
    # Classes never match each other.
    assert all(o.class_name == "car" for o in outputs[11].values() if o.track_id in (1, 2))


def test_lifter_gives_velocity_of_a_2d_track() -> None:
    lifter = TrackLifter(Track3DConfig())
    for t in range(30):
        position, velocity = lifter.update(t, 7, np.array([1.0, 1.65, 30.0 - 0.4 * t]), COV)
    np.testing.assert_allclose(velocity, [0.0, 0.0, -4.0], atol=0.05)


def test_3d_metrics_by_hand() -> None:
    seq = Sequence3D("s", "car", 3)
    for t in range(3):
        seq.add_gt(t, 1, [0.0, 0.0, 10.0 + t])
        seq.add_gt(t, 2, [5.0, 0.0, 10.0])
        seq.add_track(t, 7, [0.0, 0.0, 10.5 + t])  # 0.5 m off
        seq.add_track(t, 8 if t < 2 else 9, [5.0, 0.0, 10.0])  # id switch in frame 2
    seq.add_track(1, 10, [20.0, 0.0, 30.0])  # a false positive
    s = score_sequences([seq])
    assert (s["TP"], s["FN"], s["FP"], s["IDS"]) == (6, 0, 1, 1)
    assert s["MOTA"] == pytest.approx(1 - 2 / 6) and s["MOTP_m"] == pytest.approx(0.25)
    # 2.5 m away is no match at the 2 m threshold.
    far = Sequence3D("s", "car", 1)
    far.add_gt(0, 1, [0.0, 0.0, 10.0])
    far.add_track(0, 1, [0.0, 0.0, 12.5])
    assert (score_sequences([far])["TP"], score_sequences([far])["FP"]) == (0, 1)


def test_oracle_on_real_labels() -> None:
    root = SHARED_DATA / "kitti_tracking"
    if not (root / "calib").is_dir():
        pytest.skip(f"KITTI tracking labels not found at {root} (set SEGTRACK_SHARED_DATA)")
    geo = load_sequence_geometry(root, "0014")
    options = default_options(Track3DConfig())
    scores = {}
    for level in (0.0, 1.0):
        dets = noisy_detections("0014", geo.labels, geo.camera, len(geo.poses), level, OracleNoise(), seed=0)
        again = noisy_detections("0014", geo.labels, geo.camera, len(geo.poses), level, OracleNoise(), seed=0)
        assert all(a[0] == b[0] and np.array_equal(a[1], b[1]) for fa, fb in zip(dets, again) for a, b in zip(fa, fb))
        for name in ("kalman", "kalman_no_ego"):
            tracks, seconds = run_option(options[name], dets, geo.poses)
            scores[name, level] = score_option([(ground_truth_sequences("0014", geo.labels, len(geo.poses)), tracks)], seconds, len(geo.poses))
    # Exact detections: only the first min_hits - 1 frames of each track are missed.
    assert scores["kalman", 0.0]["MOTA_car"] > 0.9 and scores["kalman", 0.0]["IDS_car"] == 0
    assert scores["kalman", 1.0]["MOTA_car"] < scores["kalman", 0.0]["MOTA_car"]
    # Ego-motion compensation helps: parked cars stand still in world coordinates.
    assert scores["kalman", 0.0]["MOTA_car"] >= scores["kalman_no_ego", 0.0]["MOTA_car"]
    assert scores["kalman", 0.0]["fps"] > 50
