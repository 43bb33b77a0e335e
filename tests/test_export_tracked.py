"""Network + tracker in one TorchScript file: same <seq>.txt as `segtrack track` from a process
that imports only torch and torchvision, the window schedule inside, metadata, the resize, errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import yaml

from segtrack.cli import main
from segtrack.data import encode_mask, read_mots_txt
from segtrack.deploy import ExportFormatError, ExportOptions, export_checkpoint, load_exported, read_metadata
from segtrack.deploy.run_tracked import frame_files, rle_string
from segtrack.deploy.run_tracked import main as runner_main
from segtrack.inference import plan_windows

from test_export_module import LOW_TRACKER, save_checkpoint, tiny_config

REPO = Path(__file__).resolve().parents[1]
RUNNER = REPO / "segtrack" / "deploy" / "run_tracked.py"
H, W, FRAMES, T = 72, 128, 9, 4  # the clip: 9 frames of the real video downscaled to 128x72
MODULE_ERRORS = (RuntimeError, torch.jit.Error)  # torch.jit.Error is no RuntimeError on torch 2.14


def write_clip(video: Path, folder: Path, frames: int = FRAMES, size: tuple[int, int] = (H, W)) -> Path:
    """The first ``frames`` frames of ``video`` resized to ``size`` (h, w), as 000000.png ..."""
    folder.mkdir(parents=True)
    capture = cv2.VideoCapture(str(video))
    for i in range(frames):
        ok, image = capture.read()
        assert ok, f"{video}: frame {i} unreadable"
        small = cv2.resize(image, (size[1], size[0]), interpolation=cv2.INTER_AREA)
        assert cv2.imwrite(str(folder / f"{i:06d}.png"), small)
    capture.release()
    return folder


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory, car_video: Path) -> dict:
    folder = tmp_path_factory.mktemp("tracked")
    # No min/max size: the network runs at the clip's own size, so the whole file is bitwise.
    ckpt = save_checkpoint(folder / "tiny.ckpt", tiny_config())
    tracker_yaml = folder / "low.yaml"
    tracker_yaml.write_text(yaml.safe_dump({"classes": {"car": LOW_TRACKER["classes"]["car"],
                                                        "pedestrian": LOW_TRACKER["classes"]["pedestrian"]}}))
    model = folder / "tracked.pt"
    rc = main(["export", "--checkpoint", str(ckpt), "--out", str(model), "--window", str(T), "--with-tracker",
               "--tracker", str(tracker_yaml)])
    assert rc == 0
    return {"ckpt": ckpt, "model": model, "tracker": tracker_yaml, "frames": write_clip(car_video, folder / "clip")}


def track_txt(setup: dict, out: Path, ckpt: Path | None = None, source: Path | None = None) -> str:
    source = source or setup["frames"]
    rc = main(["track", "--checkpoint", str(ckpt or setup["ckpt"]), "--source", str(source), "--out", str(out),
               "--window", str(T), "--tracker", str(setup["tracker"]), "--no-video", "--quiet"])
    assert rc == 0
    return (out / f"{source.name}.txt").read_text()


# Runs run_tracked.py as a plain script (the file alone, as a deployment carries it) and lists
# the modules it loaded.
CHILD = """
import json, runpy, sys
script = sys.argv[1]
sys.argv = [script, *sys.argv[2:]]
try:
    runpy.run_path(script, run_name="__main__")
except SystemExit as exit:
    code = exit.code
print(json.dumps({"rc": code, "modules": sorted(m.split(".")[0] for m in sys.modules)}))
"""


def run_child(*args: str) -> tuple[dict, subprocess.CompletedProcess]:
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, str(RUNNER), *args], env={**os.environ, "OMP_NUM_THREADS": "1"},
        capture_output=True, text=True, timeout=180, cwd="/",
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1]), proc


def test_file_equals_segtrack_track_in_a_torch_only_process(setup: dict, tmp_path: Path) -> None:
    out = tmp_path / "clip.txt"
    report, proc = run_child("--model", str(setup["model"]), "--frames", str(setup["frames"]), "--out", str(out),
                             "--threads", "1")
    assert report["rc"] == 0, proc.stderr
    loaded = set(report["modules"])
    assert "torch" in loaded and "torchvision" in loaded
    assert not loaded & {"segtrack", "numpy_tracker", "cv2", "scipy", "pycocotools", "lightning"}, sorted(loaded)
    assert f"{FRAMES} frames" in proc.stdout

    reference = track_txt(setup, tmp_path / "track")
    assert out.read_text() == reference
    result = read_mots_txt(out)
    # low thresholds: objects in most frames, several ids, at the source size
    assert len(result.frames) >= FRAMES - 2 and len({o.obj_id for o in result.objects()}) >= 2
    assert all((o.height, o.width) == (H, W) for o in result.objects())


def test_schedule_inside_the_file_any_push_size(setup: dict) -> None:
    """Frames pushed one at a time, all at once, in uneven groups or through one reused buffer:
    the same frames come out, once each, in order, with the same tracks; reset() starts ids
    again at 1."""
    module, meta = torch.jit.load(str(setup["model"])), read_metadata(setup["model"])
    assert (meta["window"], meta["keep"], meta["offset"]) == (T, 2, 0)  # bilstm: keep T // 2
    files = frame_files(setup["frames"])
    images = torch.stack([torch.from_numpy(cv2.imread(str(p))[:, :, ::-1].copy()).permute(2, 0, 1) for _, p in files])

    def run(groups: list[int]) -> list[dict]:
        module.reset()
        out, start = [], 0
        for n in groups:
            out.extend(module(images[start:start + n]))
            start += n
        return out + module.finish()

    def run_reusing_one_buffer() -> list[dict]:
        # a caller that overwrites its frame memory after each push (libtorch's from_blob on a reused buffer)
        module.reset()
        buffer, out = torch.empty_like(images[:1]), []
        for i in range(FRAMES):
            buffer.copy_(images[i:i + 1])
            out.extend(module(buffer))
            buffer.zero_()
        return out + module.finish()

    runs = [run([1] * FRAMES), run([FRAMES]), run([3, 1, 5]), run_reusing_one_buffer()]
    # frames come out as soon as their window ran: after frames 4, 6, 8 and at finish
    module.reset()
    emitted = [len(module(images[i:i + 1])) for i in range(FRAMES)] + [len(module.finish())]
    plans = plan_windows(FRAMES, T, 2)
    assert sum(emitted) == FRAMES and emitted[T - 1] == plans[0].emit_stop - plans[0].emit_start
    for out in runs:
        assert [int(r["position"]) for r in out] == list(range(FRAMES))
        for a, b in zip(runs[0], out):
            assert all(torch.equal(a[k], b[k]) for k in ("track_ids", "classes", "boxes", "scores", "masks"))
    ids = torch.cat([r["track_ids"] for r in runs[1]])
    assert ids.numel() > 0 and int(ids.min()) == 1
    with pytest.raises(MODULE_ERRORS, match="finish\\(\\) ended this sequence; call reset\\(\\)"):
        module(images[:1])
    module.reset()
    module(images[:2])
    with pytest.raises(MODULE_ERRORS, match="every frame of a sequence has one size"):
        module(images[:1, :, :40])
    module.reset()
    with pytest.raises(MODULE_ERRORS, match="frames must be uint8"):
        module(images[:1].float())


def test_centred_band_and_fixed_size(setup: dict, car_video: Path, tmp_path: Path) -> None:
    """conv3d (keep T - 2, band at offset 1), a config's stream_overlap, and a fixed export size
    equal to the source: the file's txt is `segtrack track`'s."""
    for name, cfg in (("c3d", tiny_config(temporal="conv3d", temporal_layers=1)),
                      ("overlap", tiny_config(stream_overlap=1))):
        ckpt = save_checkpoint(tmp_path / f"{name}.ckpt", cfg)
        model = tmp_path / f"{name}.pt"
        export_checkpoint(ckpt, model, ExportOptions(window=T, height=H, width=W, with_tracker=True),
                          setup["tracker"])
        meta = read_metadata(model)
        assert (meta["keep"], meta["offset"]) == ((2, 1) if name == "c3d" else (3, 0))
        assert runner_main(["--model", str(model), "--frames", str(setup["frames"]), "--out", str(tmp_path / f"{name}.txt")]) == 0
        reference = track_txt(setup, tmp_path / f"track_{name}", ckpt=ckpt)
        assert (tmp_path / f"{name}.txt").read_text() == reference and reference.count("\n") >= FRAMES


def test_resize_inside_the_file_is_opencv_area_within_one_level(setup: dict, car_video: Path, tmp_path: Path) -> None:
    """Sources larger than the network's input: the file resizes like cv2.INTER_AREA, to one level."""
    ckpt = save_checkpoint(tmp_path / "sized.ckpt", tiny_config(min_size=48, max_size=96))
    model = tmp_path / "sized.pt"
    export_checkpoint(ckpt, model, ExportOptions(window=T, with_tracker=True), setup["tracker"])
    module = torch.jit.load(str(model))
    capture = cv2.VideoCapture(str(car_video))
    ok, bgr = capture.read()
    capture.release()
    assert ok
    rgb = np.ascontiguousarray(bgr[:, :, ::-1])  # 432x768
    assert tuple(module.network_size(432, 768)) == (48, 85)  # inference_size's rule
    module.reset()
    module(torch.from_numpy(rgb).permute(2, 0, 1)[None])
    # down (area average): off by one at < 0.1 % of the pixels; up or up-and-down (OpenCV's
    # fixed-point interpolation, here float64): off by one at ~6 %; an integer factor: exact
    for size, share in (((48, 85), 1e-3), ((100, 40), 1e-3), ((500, 900), 0.1), ((600, 400), 0.1), ((864, 1536), 0.0)):
        module.input_size = list(size)
        ours = module.resize(torch.from_numpy(rgb).permute(2, 0, 1)[None])[0].numpy().astype(int)
        theirs = cv2.resize(rgb, (size[1], size[0]), interpolation=cv2.INTER_AREA).astype(int)
        diff = np.abs(ours - theirs)
        assert ours.shape == theirs.shape and diff.max() <= 1 and (diff > 0).mean() <= share, (size, diff.max(), (diff > 0).mean())
    # and the run over such a source writes tracks at the source size
    frames = write_clip(car_video, tmp_path / "big", frames=5, size=(144, 256))
    out = tmp_path / "big.txt"
    assert runner_main(["--model", str(model), "--frames", str(frames), "--out", str(out)]) == 0
    assert all((o.height, o.width) == (144, 256) for o in read_mots_txt(out).objects())


def test_metadata_states_contents_torch_and_deprecation(setup: dict) -> None:
    meta = read_metadata(setup["model"])
    assert meta["format_version"] == 2 and meta["contents"] == "network+tracker"
    assert set(meta["outputs"]) == {"position", "track_ids", "classes", "scores", "boxes", "masks"}
    note = meta["torchscript"]
    assert note["torch_version"] == torch.__version__ == meta["torch_version"]
    assert "FutureWarning: `torch.jit.script` is deprecated. Please switch to `torch.compile` or `torch.export`." in note["script_warnings"]
    assert note["deprecated_upstream"] and torch.__version__.split("+")[0] in note["expected_to_load"]
    stored = meta["tracker"]["classes"]
    assert stored["car"]["score_threshold"] == 0.0 and stored["pedestrian"]["keep_alive"] == 4
    with open(setup["tracker"]) as handle:
        assert yaml.safe_load(handle)["classes"]["car"]["min_mask_area"] == stored["car"]["min_mask_area"]


def test_wrong_kind_of_file_and_bad_arguments(setup: dict, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(ExportFormatError, match="holds network \\+ tracker .*run_tracked"):
        load_exported(setup["model"])
    network_only = tmp_path / "net.pt"
    export_checkpoint(setup["ckpt"], network_only, ExportOptions(window=T, verify=False))
    args = ["--frames", str(setup["frames"])]
    assert runner_main(["--model", str(network_only), *args, "--out", str(tmp_path / "a.txt")]) == 2
    assert "not a network + tracker file" in capsys.readouterr().err
    existing = tmp_path / "b.txt"
    existing.write_text("mine\n")
    assert runner_main(["--model", str(setup["model"]), *args, "--out", str(existing)]) == 2
    assert "exists; pass --overwrite" in capsys.readouterr().err and existing.read_text() == "mine\n"
    assert runner_main(["--model", str(setup["model"]), "--frames", str(tmp_path / "none"), "--out", str(tmp_path / "c.txt")]) == 2
    assert "expected a folder of PNG/JPEG frames" in capsys.readouterr().err
    assert not (tmp_path / "a.txt").exists() and not (tmp_path / "c.txt").exists()


def test_rle_string_is_pycocotools(setup: dict) -> None:
    rng = np.random.default_rng(0)
    for i in range(200):
        h, w = (int(v) for v in rng.integers(1, 50, 2))
        mask = rng.random((h, w)) < rng.random()
        if i % 4 == 0:  # large runs: multi-group, negative differences
            mask = np.zeros((h, w), bool)
            mask[int(rng.integers(0, h)):, int(rng.integers(0, w)):] = True
        assert rle_string(torch.from_numpy(mask)) == encode_mask(mask)
