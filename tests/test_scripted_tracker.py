"""The TorchScript tracker (segtrack/deploy/scripted_tracker.py) against segtrack.tracking.Tracker.

Parity: the oracle benchmark's detections (bench/oracle_tracking.py: real KITTI MOTS val ground
truth with controlled noise) go to the NumPy tracker here and, saved with torch.save, to the
scripted tracker saved with torch.jit.save and run in a subprocess that imports only torch; the
<seq>.txt files that segtrack's writer makes from both must be the same bytes.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

from segtrack.data import MotsSequence, read_mots_txt, write_mots_txt
from segtrack.deploy.scripted_tracker import ScriptedTracker
from segtrack.tracking import FrameDetections, MaskCrop, TrackedObject, Tracker, TrackerConfig, tracked_to_mots

from test_tracking_oracle import _bench  # bench/oracle_tracking.py loaded as a module

# Val sequences and the number of frames of each (from frame 0) the parity test tracks.
PARITY_SEQUENCES = {"0014": 40, "0016": 25}
PARITY_LEVELS = (0.0, 0.5)




def _low_scores(config: TrackerConfig) -> TrackerConfig:
    # Oracle scores are uniform in [0.95, 1): these thresholds make about half of them low.
    classes = {cid: dataclasses.replace(cc, score_threshold=0.975, low_score_threshold=0.955) for cid, cc in config.classes.items()}
    return dataclasses.replace(config, classes=classes)


PARITY_OPTIONS = {
    "default": lambda c: c,
    "kalman": lambda c: dataclasses.replace(c, kalman=True, motion_weight=0.2),
    "low-score": _low_scores,
}
MORE_OPTIONS = {
    "nsa": lambda c: dataclasses.replace(c, kalman=True, motion_weight=0.2, nsa=True),
    "ema": lambda c: dataclasses.replace(c, embedding_update="ema", ema_momentum=0.9),
    "n_init=2": lambda c: dataclasses.replace(c, n_init=2),
    "mask-iou": lambda c: dataclasses.replace(c, mask_iou_weight=0.3),
    "nearest": lambda c: dataclasses.replace(c, overlap_priority="nearest"),
    "cascade": lambda c: dataclasses.replace(c, matching="cascade"),
    "all": lambda c: _low_scores(
        dataclasses.replace(c, kalman=True, motion_weight=0.3, nsa=True, embedding_update="ema", n_init=2, mask_iou_weight=0.2)
    ),
}

# Runs in the subprocess: torch only. Detections come as tight crops (full-frame masks of a whole
# sequence would take gigabytes); "forward" runs paste them into frames and send the output masks
# back as crops, "forward_crops" runs hand the crops over as they are. Each model is loaded once
# and reset between its runs.
RUNNER = textwrap.dedent(
    """
    import json, sys
    import torch

    def paste(frame):
        n = frame["labels"].shape[0]
        height, width = frame["size"].tolist()
        masks = torch.zeros(n, height, width, dtype=torch.bool)
        for i, (x, y) in enumerate(frame["offsets"].tolist()):
            crop = frame["crops"][i]
            masks[i, y : y + crop.shape[0], x : x + crop.shape[1]] = crop
        return masks

    def crop(mask):
        data = mask.to(torch.uint8)  # max over bytes: torch's any() over a bool frame is far slower
        rows = torch.nonzero(data.amax(1)).reshape(-1)
        cols = torch.nonzero(data.amax(0)).reshape(-1)
        if rows.numel() == 0:
            return mask[:0, :0].clone(), 0, 0
        y1, y2, x1, x2 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
        return mask[y1:y2, x1:x2].clone(), x1, y1

    def track(tracker, frame, entry):
        if entry == "forward":
            out = tracker(frame["boxes"], frame["labels"], frame["scores"], paste(frame), frame["embeddings"])
            crops = [crop(m) for m in out["masks"]]
            size = list(out["masks"].shape[1:])
            return out, [c for c, _, _ in crops], [[x, y] for _, x, y in crops], size
        height, width = frame["size"].tolist()
        out, crops = tracker.forward_crops(frame["boxes"], frame["labels"], frame["scores"], frame["crops"],
                                           frame["offsets"], height, width, frame["embeddings"])
        return out, crops, [[b[0], b[1]] for b in out["mask_boxes"].tolist()], [height, width]

    jobs = json.loads(open(sys.argv[1]).read())
    runs = 0
    for job in jobs:
        tracker = torch.jit.load(job["model"])
        # The deployed executor optimises each method on its first calls (about a CPU second per
        # model); jobs marked so run the same graph unoptimised, which skips that warm-up.
        with torch.jit.optimized_execution(job["optimized"]):
            for run in job["runs"]:
                tracker.reset()
                results = []
                for frame in torch.load(run["detections"], weights_only=True):
                    out, crops, offsets, size = track(tracker, frame, run["entry"])
                    results.append({
                        "track_ids": out["track_ids"], "classes": out["classes"], "scores": out["scores"], "boxes": out["boxes"],
                        "crops": crops, "offsets": torch.tensor(offsets, dtype=torch.int64).reshape(-1, 2),
                        "size": torch.tensor(size, dtype=torch.int64),
                    })
                torch.save(results, run["out"])
                runs += 1
    leaked = sorted(m for m in sys.modules if m == "segtrack" or m.startswith("segtrack."))
    assert not leaked, leaked
    print("runs", runs)
    """
)


def _frame_record(dets: FrameDetections) -> dict:
    return {
        "boxes": torch.from_numpy(dets.boxes.copy()),
        "labels": torch.from_numpy(dets.labels.copy()),
        "scores": torch.from_numpy(dets.scores.copy()),
        "embeddings": torch.from_numpy(dets.embeddings.copy()),
        "crops": [torch.from_numpy(c.crop.copy()) for c in dets.crops],
        "offsets": torch.tensor([[c.x, c.y] for c in dets.crops], dtype=torch.int64).reshape(-1, 2),
        "size": torch.tensor([dets.height, dets.width], dtype=torch.int64),
    }


def _python_txt(config: TrackerConfig, name: str, frames: list[FrameDetections], path: Path) -> int:
    tracker = Tracker(config)
    objects = []
    for t, dets in enumerate(frames):
        objects += tracked_to_mots(t, tracker.update(dets), dets.height, dets.width)
    write_mots_txt(path, MotsSequence.from_objects(name, objects))
    return len(objects)


def _scripted_txt(name: str, results: list[dict], path: Path) -> None:
    objects = []
    for t, out in enumerate(results):
        height, width = out["size"].tolist()
        tracked = [
            TrackedObject(int(i), int(c), float(s), MaskCrop(crop.numpy(), x, y, height, width), box.numpy())
            for i, c, s, box, crop, (x, y) in zip(
                out["track_ids"].tolist(), out["classes"].tolist(), out["scores"].tolist(), out["boxes"],
                out["crops"], out["offsets"].tolist(),
            )
        ]
        objects += tracked_to_mots(t, tracked, height, width)
    write_mots_txt(path, MotsSequence.from_objects(name, objects))


# What the parity fixture runs: (option table, sequences -> frames, noise levels, entries, whether
# with the deployed (optimising) TorchScript executor).
PARITY_PLAN = (
    (PARITY_OPTIONS, PARITY_SEQUENCES, PARITY_LEVELS, ("forward", "forward_crops"), True),
    (MORE_OPTIONS, {"0014": 30}, (0.5,), ("forward",), False),
)


@pytest.fixture(scope="module")
def parity(tmp_path_factory: pytest.TempPathFactory, kitti_mots_dir: Path) -> dict[str, tuple[bytes, bytes, int]]:
    """Both trackers on the oracle detections of :data:`PARITY_PLAN`, the scripted ones in one
    torch-only subprocess; maps ``<entry>_<option>_<sequence>_<noise>`` to (Python txt bytes,
    scripted txt bytes, number of tracked objects)."""
    tmp_path = tmp_path_factory.mktemp("parity")
    bench = _bench()
    base = bench.Noise(drop=0.1, morph=0.5, embedding=0.7, fp=1.0)
    detections: dict[tuple[str, float, int], tuple[list[FrameDetections], Path]] = {}
    jobs, python = [], {}
    for options, sequences, levels, entries, optimized in PARITY_PLAN:
        inputs = []
        for i, (name, num_frames) in enumerate(sequences.items()):
            gt = read_mots_txt(kitti_mots_dir / "instances_txt" / f"{name}.txt", name=name)
            height, width = gt.image_size
            for level in levels:
                key = (name, level, num_frames)
                if key not in detections:
                    oracle = bench.make_oracle_detections(gt, num_frames, base.scaled(level), seed=i * 1009 + int(level * 1000))
                    frames = [f.decode(height, width) for f in oracle]
                    det_path = tmp_path / f"dets_{name}_{level:g}_{num_frames}.pt"
                    torch.save([_frame_record(d) for d in frames], det_path)
                    detections[key] = (frames, det_path)
                inputs.append((name, level, num_frames))
        for option, change in options.items():
            config = change(TrackerConfig())
            model_path = tmp_path / f"tracker_{option}.pt"
            torch.jit.save(torch.jit.script(ScriptedTracker(config)), str(model_path))
            runs = []
            for name, level, num_frames in inputs:
                frames, det_path = detections[(name, level, num_frames)]
                stem = f"{option}_{name}_{level:g}"
                path = tmp_path / f"python_{stem}.txt"
                python[stem] = (path, _python_txt(config, name, frames, path))
                for entry in entries:
                    runs.append({
                        "detections": str(det_path), "out": str(tmp_path / f"out_{entry}_{stem}.pt"), "entry": entry,
                        "key": f"{entry}_{stem}", "stem": stem, "name": name,
                    })
            jobs.append({"model": str(model_path), "runs": runs, "optimized": optimized})
    (tmp_path / "jobs.json").write_text(json.dumps(jobs))
    (tmp_path / "runner.py").write_text(RUNNER)
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", PYTHONPATH="")
    proc = subprocess.run(
        [sys.executable, str(tmp_path / "runner.py"), str(tmp_path / "jobs.json")],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    total = sum(len(job["runs"]) for job in jobs)
    assert f"runs {total}" in proc.stdout
    compared = {}
    for job in jobs:
        for run in job["runs"]:
            key = run["key"]
            scripted_path = tmp_path / f"scripted_{key}.txt"
            _scripted_txt(run["name"], torch.load(run["out"], weights_only=True), scripted_path)
            python_path, count = python[run["stem"]]
            compared[key] = (python_path.read_bytes(), scripted_path.read_bytes(), count)
    return compared


def _check_parity(parity: dict[str, tuple[bytes, bytes, int]], entry: str, options: dict, sequences: dict[str, int], levels: tuple[float, ...]) -> None:
    """The scripted tracker's txt equals the Python tracker's, byte for byte, for every case
    (each file holding enough tracked objects for the comparison to say something)."""
    for option in options:
        for name in sequences:
            for level in levels:
                key = f"{entry}_{option}_{name}_{level:g}"
                want, got, count = parity[key]
                assert count > 50, f"{key}: only {count} tracked objects; the comparison would say little"
                assert got == want, f"{key}: the scripted tracker's txt differs from the Python tracker's"


def test_parity_with_the_python_tracker_in_a_torch_only_process(parity) -> None:
    _check_parity(parity, "forward", PARITY_OPTIONS, PARITY_SEQUENCES, PARITY_LEVELS)


def test_parity_of_the_other_options(parity) -> None:
    _check_parity(parity, "forward", MORE_OPTIONS, {"0014": 30}, (0.5,))


def test_parity_of_forward_crops(parity) -> None:
    _check_parity(parity, "forward_crops", PARITY_OPTIONS, PARITY_SEQUENCES, PARITY_LEVELS)


# -- unit tests ------------------------------------------------------------------------------

H, W, D = 40, 60, 8


def _frame(boxes: list[tuple[int, int, int, int]], labels: list[int], codes: list[int], scores: list[float] | None = None):
    """Box-shaped masks at ``boxes``, one-hot embeddings ``codes`` (same code = same object)."""
    n = len(boxes)
    masks = np.zeros((n, H, W), bool)
    for i, (x1, y1, x2, y2) in enumerate(boxes):
        masks[i, y1:y2, x1:x2] = True
    emb = np.zeros((n, D), np.float32)
    emb[np.arange(n), codes] = 1.0
    scores_ = np.full(n, 0.99, np.float32) if scores is None else np.asarray(scores, np.float32)
    arrays = (np.asarray(boxes, np.float32).reshape(n, 4), np.asarray(labels, np.int64), scores_, masks, emb)
    return FrameDetections(*arrays), tuple(torch.from_numpy(a) for a in arrays)


@pytest.fixture(scope="module")
def scripted_default():
    return torch.jit.script(ScriptedTracker(TrackerConfig()))


def _ids(out: dict) -> list[int]:
    return out["track_ids"].tolist()


def test_ids_skip_10000_and_match_the_python_tracker(scripted_default) -> None:
    tracker = scripted_default
    tracker.reset()
    python = Tracker(TrackerConfig())
    tracker.next_id = 9998
    python._next_id = 9998
    dets, args = _frame([(0, 0, 10, 10), (20, 0, 30, 10), (40, 0, 50, 10)], [1, 1, 2], [0, 1, 2])
    out = tracker(*args)
    assert _ids(out) == [9998, 9999, 10001] == [o.track_id for o in python.update(dets)]
    assert out["classes"].tolist() == [1, 1, 2]


def test_ids_are_never_reused_and_reset_restarts_them(scripted_default) -> None:
    tracker = scripted_default
    tracker.reset()
    first, args1 = _frame([(0, 0, 10, 10)], [1], [0])
    assert _ids(tracker(*args1)) == [1]
    empty = tuple(torch.from_numpy(a) for a in (np.zeros((0, 4), np.float32), np.zeros(0, np.int64), np.zeros(0, np.float32),
                                                  np.zeros((0, H, W), bool), np.zeros((0, D), np.float32)))
    for _ in range(5):  # car keep_alive is 4: the track dies on the fifth empty frame
        out = tracker(*empty)
        assert out["track_ids"].shape == (0,) and out["masks"].shape == (0, H, W) and out["boxes"].shape == (0, 4)
    assert tracker.track_ids.numel() == 0
    _, again = _frame([(0, 0, 10, 10)], [1], [0])
    assert _ids(tracker(*again)) == [2]  # the same object, a new id: 1 is never given twice
    tracker.reset()
    assert _ids(tracker(*again)) == [1]


def test_empty_frames_first_and_keep_alive_across_them(scripted_default) -> None:
    tracker = scripted_default
    tracker.reset()
    python = Tracker(TrackerConfig())
    empty_dets = FrameDetections.empty(H, W, D)
    empty = (torch.zeros(0, 4), torch.zeros(0, dtype=torch.int64), torch.zeros(0), torch.zeros(0, H, W, dtype=torch.bool), torch.zeros(0, 0))
    assert tracker(*empty)["masks"].shape == (0, H, W)
    python.update(empty_dets)
    frames = [_frame([(0, 0, 10, 10), (30, 5, 45, 20)], [1, 2], [0, 1]), _frame([], [], []), _frame([(1, 0, 11, 10)], [1], [0])]
    for dets, args in frames:
        out = tracker(*args)
        ref = python.update(dets)
        assert _ids(out) == [o.track_id for o in ref]
    assert _ids(out) == [1]  # the car kept its id over the empty frame


def test_disjoint_masks_go_to_the_higher_score() -> None:
    tracker = torch.jit.script(ScriptedTracker(TrackerConfig()))
    python = Tracker(TrackerConfig())
    dets, args = _frame([(0, 0, 20, 20), (10, 10, 30, 30)], [1, 1], [0, 1], scores=[0.9, 0.99])
    out = tracker(*args)
    ref = python.update(dets)
    masks = out["masks"].numpy()
    assert not (masks[0] & masks[1]).any() and masks[1, 10:20, 10:20].all()
    for o, m in zip(ref, masks):
        np.testing.assert_array_equal(o.mask, m)


def test_bad_inputs_and_a_changed_frame_size_are_refused(scripted_default) -> None:
    tracker = scripted_default
    tracker.reset()
    _, args = _frame([(0, 0, 10, 10)], [1], [0])
    boxes, labels, scores, masks, emb = args
    with pytest.raises(Exception, match="boxes must be"):
        tracker(boxes[:, :3], labels, scores, masks, emb)
    with pytest.raises(Exception, match="scores must lie in"):
        tracker(boxes, labels, scores + 1.0, masks, emb)
    tracker(*args)
    with pytest.raises(Exception, match="call reset"):
        tracker(boxes, labels, scores, torch.zeros(1, H + 1, W, dtype=torch.bool), emb)
    with pytest.raises(Exception, match="embeddings"):
        tracker(boxes, labels, scores, masks, torch.zeros(1, D + 1))


def test_invalid_options_are_refused_at_construction() -> None:
    config = TrackerConfig()
    config.matching = "hungarian"  # set after construction, so only the tracker can catch it
    with pytest.raises(ValueError, match="matching"):
        ScriptedTracker(config)
    with pytest.raises(TypeError, match="TrackerConfig"):
        ScriptedTracker({"kalman": True})  # type: ignore[arg-type]


def test_config_is_readable_from_the_scripted_module() -> None:
    config = TrackerConfig(kalman=True, motion_weight=0.2, n_init=2)
    tracker = torch.jit.script(ScriptedTracker(config))
    assert tracker.kalman is True and tracker.motion_weight == 0.2 and tracker.n_init == 2
    assert tracker.class_ids == [1, 2] and tracker.score_thresholds == [0.85, 0.94] and tracker.keep_alives == [4, 6]
    assert TrackerConfig.from_dict(__import__("yaml").safe_load(tracker.config_yaml)) == config


def test_a_sequence_after_reset_gives_the_same_tracks(scripted_default) -> None:
    tracker = scripted_default
    frames = [
        _frame([(0, 0, 10, 10), (5, 5, 20, 20)], [1, 1], [0, 1]),
        _frame([(1, 0, 11, 10), (6, 5, 21, 20), (30, 0, 40, 30)], [1, 1, 2], [0, 1, 2]),
        _frame([(2, 0, 12, 10)], [1], [0]),
    ]
    runs = []
    for _ in range(2):
        tracker.reset()
        outs = [tracker(*args) for _, args in frames]
        runs.append([(o["track_ids"].tolist(), o["masks"].numpy().tobytes()) for o in outs])
        assert len(tracker.crops) == tracker.track_ids.numel() == tracker.mask_boxes.shape[0]
    assert runs[0] == runs[1]


def _as_crops(args: tuple, pad: int = 0) -> tuple:
    """:meth:`forward_crops` inputs from :func:`_frame`'s tensors: each mask's tight box grown by
    ``pad`` pixels (clamped to the frame), so the crops need not be tight."""
    boxes, labels, scores, masks, emb = args
    crops, offsets = [], []
    for m in masks:
        ys, xs = torch.nonzero(m, as_tuple=True)
        x1, y1 = max(int(xs.min()) - pad, 0), max(int(ys.min()) - pad, 0)
        x2, y2 = min(int(xs.max()) + 1 + pad, W), min(int(ys.max()) + 1 + pad, H)
        crops.append(m[y1:y2, x1:x2].clone())
        offsets.append([x1, y1])
    return boxes, labels, scores, crops, torch.tensor(offsets, dtype=torch.int64).reshape(-1, 2), H, W, emb


def test_forward_crops_gives_forward_s_tracks_from_loose_crops(scripted_default) -> None:
    tracker = scripted_default
    frames = [
        _frame([(0, 0, 20, 20), (10, 10, 30, 30)], [1, 1], [0, 1], scores=[0.9, 0.99]),
        _frame([(1, 0, 21, 20), (11, 10, 31, 30), (40, 0, 50, 35)], [1, 1, 2], [0, 1, 2]),
        _frame([], [], []),
        _frame([(2, 1, 22, 21)], [1], [0]),
    ]
    full, cropped = [], []
    tracker.reset()
    for _, args in frames:
        out = tracker(*args)
        full.append((out["track_ids"].tolist(), out["boxes"].tolist(), out["masks"].numpy().tobytes()))
    tracker.reset()
    for _, args in frames:
        if args[0].shape[0] == 0:
            out, crops = tracker.forward_crops(args[0], args[1], args[2], [], torch.zeros(0, 2, dtype=torch.int64), H, W, args[4])
        else:
            out, crops = tracker.forward_crops(*_as_crops(args, pad=3))
        masks = torch.zeros(len(crops), H, W, dtype=torch.bool)
        for i, ((x1, y1, x2, y2), crop) in enumerate(zip(out["mask_boxes"].tolist(), crops)):
            assert crop.shape == (y2 - y1, x2 - x1)
            masks[i, y1:y2, x1:x2] = crop
        cropped.append((out["track_ids"].tolist(), out["boxes"].tolist(), masks.numpy().tobytes()))
    assert cropped == full
    assert [ids for ids, _, _ in full] == [[1, 2], [1, 2, 3], [], [1]]
    tracker.reset()
    out, crops = tracker.forward_crops(*_as_crops(frames[0][1]))
    assert out["mask_boxes"].tolist() == [[0, 0, 20, 20], [10, 10, 30, 30]]
    assert not bool(crops[0][10:20, 10:20].any()) and bool(crops[1].all())


def test_forward_crops_refuses_crops_outside_the_frame_and_bad_offsets(scripted_default) -> None:
    tracker = scripted_default
    tracker.reset()
    _, args = _frame([(0, 0, 10, 10)], [1], [0])
    boxes, labels, scores, crops, offsets, h, w, emb = _as_crops(args)
    with pytest.raises(Exception, match="does not fit"):
        tracker.forward_crops(boxes, labels, scores, crops, torch.tensor([[W - 5, 0]]), h, w, emb)
    with pytest.raises(Exception, match="offsets must be"):
        tracker.forward_crops(boxes, labels, scores, crops, offsets.float(), h, w, emb)
    with pytest.raises(Exception, match="crops\\[0\\] must be"):
        tracker.forward_crops(boxes, labels, scores, [crops[0][0]], offsets, h, w, emb)
    with pytest.raises(Exception, match="boxes must be"):
        tracker.forward_crops(boxes, labels, scores, crops + crops, torch.cat([offsets, offsets]), h, w, emb)
