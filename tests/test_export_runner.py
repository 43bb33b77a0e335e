"""The standalone runner: same <seq>.txt as infer.py, no segtrack model code imported, errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from segtrack.cli import main
from segtrack.data import read_mots_txt
from segtrack.deploy import ExportOptions, export_checkpoint
from segtrack.deploy.run_exported import main as runner_main
from segtrack.deploy.run_exported import run_exported
from segtrack.inference import OutputOptions

from test_export_module import save_checkpoint, tiny_config

REPO = Path(__file__).resolve().parents[1]
H, W, FRAMES = 60, 90, 9


def write_video(path: Path) -> Path:
    """Two bright squares moving in opposite directions over a noisy background (MJPG)."""
    rng = np.random.default_rng(0)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (W, H))
    assert writer.isOpened()
    for i in range(FRAMES):
        img = rng.integers(20, 90, (H, W, 3), dtype=np.uint8)
        img[10:28, 4 + 4 * i : 22 + 4 * i] = (230, 230, 230)
        img[34:54, 60 - 4 * i : 76 - 4 * i] = (40, 200, 240)
        writer.write(img)
    writer.release()
    return path


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> dict:
    folder = tmp_path_factory.mktemp("runner")
    # min/max size: the network runs at 48x72 on the 60x90 video, so the resize path is exercised.
    ckpt = save_checkpoint(folder / "tiny.ckpt", tiny_config(min_size=48, max_size=96))
    model = folder / "model.pt"
    export_checkpoint(ckpt, model, ExportOptions(window=4))
    return {"ckpt": ckpt, "model": model, "video": write_video(folder / "clip.avi")}


def infer_txt(setup: dict, out: Path, *extra: str) -> str:
    rc = main(["track", "--checkpoint", str(setup["ckpt"]), "--source", str(setup["video"]), "--out", str(out),
               "--no-video", "--quiet", *extra])
    assert rc == 0
    return (out / "clip.txt").read_text()


# Runs the runner as `python -m segtrack.deploy.run_exported`, then lists the segtrack modules loaded.
CHILD = """
import json, runpy, sys
sys.argv = ["run_exported", *sys.argv[1:]]
try:
    runpy.run_module("segtrack.deploy.run_exported", run_name="__main__")
except SystemExit as exit:
    code = exit.code
print(json.dumps({"rc": code, "modules": sorted(m for m in sys.modules if m.startswith(("segtrack", "lightning")))}))
"""


def test_runner_matches_infer_py_without_model_code(setup: dict, tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, "--model", str(setup["model"]), "--source", str(setup["video"]),
         "--out", str(tmp_path / "runner"), "--quiet"],
        env={**os.environ, "OMP_NUM_THREADS": "1"},  # one thread, as conftest sets for the suite
        capture_output=True, text=True, timeout=180, cwd=REPO,
    )
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["rc"] == 0, proc.stderr
    loaded = set(report["modules"])
    assert "segtrack.tracking" in loaded and "segtrack.deploy.load" in loaded
    forbidden = sorted(m for m in loaded if m.startswith(("segtrack.models", "segtrack.training", "lightning")))
    assert forbidden == []

    runner = (tmp_path / "runner" / "clip.txt").read_text()
    reference = infer_txt(setup, tmp_path / "infer", "--window", "4")
    assert runner == reference
    result = read_mots_txt(tmp_path / "runner" / "clip.txt")
    assert len(result) >= FRAMES and len(result.frames) == FRAMES  # objects tracked in every frame
    summary = json.loads((tmp_path / "runner" / "summary.json").read_text())
    assert (summary["window"], summary["keep"], summary["sequences"]["clip"]["input_size"]) == (4, 2, [48, 72])
    assert (tmp_path / "runner" / "clip_overlay.mp4").is_file()


def test_runner_with_fixed_size_and_centred_band(tmp_path: Path, setup: dict) -> None:
    """conv3d: keep = T - 2 and a centred band (offset 1); fixed export size = infer.py --input-size."""
    ckpt = save_checkpoint(tmp_path / "c3d.ckpt", tiny_config(temporal="conv3d", temporal_layers=1))
    export_checkpoint(ckpt, tmp_path / "c3d.pt", ExportOptions(window=4, height=40, width=64, verify=False))
    summary = run_exported(str(tmp_path / "c3d.pt"), str(setup["video"]), OutputOptions(tmp_path / "runner", video=False),
                           progress=False)
    assert (summary["keep"], summary["offset"]) == (2, 1)
    assert summary["sequences"]["clip"]["input_size"] == [40, 64]
    runner = (tmp_path / "runner" / "clip.txt").read_text()
    reference = infer_txt({**setup, "ckpt": ckpt}, tmp_path / "infer", "--window", "4", "--input-size", "40x64")
    assert runner == reference and runner.count("\n") >= FRAMES


def test_runner_errors(setup: dict, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    args = ["--model", str(setup["model"]), "--source", str(setup["video"]), "--quiet", "--no-video"]
    assert runner_main([*args, "--out", str(tmp_path / "a"), "--window", "5"]) == 2
    err = capsys.readouterr().err
    assert "--window 5: " in err and "accepts windows of at most 4 frames" in err
    (tmp_path / "b").mkdir()
    assert runner_main([*args, "--out", str(tmp_path / "b")]) == 2
    assert "exists; pass --overwrite" in capsys.readouterr().err
    missing = tmp_path / "none.pt"
    assert runner_main(["--model", str(missing), "--source", str(setup["video"]), "--out", str(tmp_path / "c")]) == 2
    assert f"{missing}: exported model not found" in capsys.readouterr().err
    half = tmp_path / "half.pt"
    export_checkpoint(setup["ckpt"], half, ExportOptions(window=4, half=True, verify=False))
    assert runner_main(["--model", str(half), "--source", str(setup["video"]), "--out", str(tmp_path / "d")]) == 2
    assert "float16 (--half) export runs on CUDA only" in capsys.readouterr().err
    assert not any((tmp_path / name).exists() for name in ("a", "c", "d"))


def test_runner_matches_infer_py_on_the_real_video(setup: dict, car_video: Path, tmp_path: Path) -> None:
    """20 frames of the real 768x432 video: the network runs at 48x85, outputs at the source size."""
    summary = run_exported(str(setup["model"]), str(car_video), OutputOptions(tmp_path / "runner", video=False),
                           max_frames=20, progress=False)
    assert summary["frames"] == 20 and summary["sequences"]["car-detection"]["input_size"] == [48, 85]
    runner = (tmp_path / "runner" / "car-detection.txt").read_text()
    rc = main(["track", "--checkpoint", str(setup["ckpt"]), "--source", str(car_video), "--out", str(tmp_path / "infer"),
               "--window", "4", "--max-frames", "20", "--no-video", "--quiet"])
    assert rc == 0
    assert runner == (tmp_path / "infer" / "car-detection.txt").read_text()
    result = read_mots_txt(tmp_path / "runner" / "car-detection.txt")
    assert len(result.frames) == 20 and all((o.height, o.width) == (432, 768) for o in result.objects())
