"""deploy/cpp: the libtorch program builds (CMake, torch from the pip wheel) and writes the same
KITTI MOTS txt as the Python runner of the same network + tracker file, on a clip of the real video.

The build goes to build/cpp in the repository (ignored by git) and is reused by later runs; a
first build (configure + compile) took 40 s on 2 idle cores and 2 min 43 s at load 11. Skipped
only where cmake or a C++ compiler is missing.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

from segtrack.data import read_mots_txt
from segtrack.deploy import ExportOptions, export_checkpoint
from segtrack.deploy.run_tracked import main as runner_main

from test_export_module import save_checkpoint, tiny_config
from test_export_tracked import FRAMES, H, T, W, write_clip

REPO = Path(__file__).resolve().parents[1]
SOURCE = REPO / "deploy" / "cpp"
BUILD = REPO / "build" / "cpp"
BUILD_TIMEOUT = 1200  # seconds: compiling against libtorch's headers is slow on 2 cores


def _missing_tools() -> str | None:
    if shutil.which("cmake") is None:
        return "cmake is not installed (apt-get install cmake)"
    if not any(shutil.which(c) for c in ("c++", "g++", "clang++")):
        return "no C++ compiler (c++, g++ or clang++) is installed"
    return None


@pytest.fixture(scope="module")
def program() -> Path:
    missing = _missing_tools()
    if missing:
        pytest.skip(f"cannot build deploy/cpp: {missing}")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    steps = [
        ["cmake", "-S", str(SOURCE), "-B", str(BUILD), f"-DSEGTRACK_PYTHON={sys.executable}", "-DCMAKE_BUILD_TYPE=Release"],
        ["cmake", "--build", str(BUILD), "-j2"],
    ]
    for step in steps:
        proc = subprocess.run(step, capture_output=True, text=True, timeout=BUILD_TIMEOUT, env=env)
        assert proc.returncode == 0, f"{' '.join(step)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    binary = BUILD / "segtrack_run"
    assert binary.is_file()
    return binary


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory, car_video: Path) -> dict:
    folder = tmp_path_factory.mktemp("cpp")
    ckpt = save_checkpoint(folder / "tiny.ckpt", tiny_config())  # the checkpoint's tracker: low thresholds
    model = folder / "tracked.pt"
    export_checkpoint(ckpt, model, ExportOptions(window=T, with_tracker=True))
    network_only = folder / "net.pt"
    export_checkpoint(ckpt, network_only, ExportOptions(window=T, verify=False))
    return {"model": model, "network_only": network_only, "frames": write_clip(car_video, folder / "clip")}


def run_program(program: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(program), *args], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})


def test_cpp_txt_equals_python_runner(program: Path, exported: dict, tmp_path: Path) -> None:
    cpp_txt, py_txt = tmp_path / "cpp.txt", tmp_path / "py.txt"
    proc = run_program(program, "--model", str(exported["model"]), "--frames", str(exported["frames"]),
                       "--out", str(cpp_txt), "--threads", "1")
    assert proc.returncode == 0, proc.stderr
    assert f"{FRAMES} frames" in proc.stdout
    assert runner_main(["--model", str(exported["model"]), "--frames", str(exported["frames"]), "--out", str(py_txt),
                        "--threads", "1"]) == 0
    assert cpp_txt.read_text() == py_txt.read_text()
    result = read_mots_txt(cpp_txt)
    assert len(result.frames) >= FRAMES - 2 and len(result) >= FRAMES
    assert all((o.height, o.width) == (H, W) for o in result.objects())


def test_cpp_reads_jpeg_frames_and_skips_nothing(program: Path, exported: dict, tmp_path: Path) -> None:
    """JPEG frames (libjpeg; not compared bitwise: decoders may differ by a level) and
    non-numeric names in natural order: every frame is tracked, in order, at its size."""
    folder = tmp_path / "jpeg"
    folder.mkdir()
    for i, png in enumerate(sorted(exported["frames"].iterdir())[:5]):
        assert cv2.imwrite(str(folder / f"frame{i}.jpg"), cv2.imread(str(png)), [cv2.IMWRITE_JPEG_QUALITY, 95])
    out = tmp_path / "jpeg.txt"
    proc = run_program(program, "--model", str(exported["model"]), "--frames", str(folder), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "5 frames" in proc.stdout
    result = read_mots_txt(out)
    assert set(result.frames) <= set(range(5)) and len(result.frames) >= 3
    assert all((o.height, o.width) == (H, W) for o in result.objects())


def test_cpp_errors(program: Path, exported: dict, tmp_path: Path) -> None:
    frames = ["--frames", str(exported["frames"])]
    proc = run_program(program, "--model", str(tmp_path / "none.pt"), *frames, "--out", str(tmp_path / "a.txt"))
    assert proc.returncode == 2 and "none.pt: model file not found" in proc.stderr
    proc = run_program(program, "--model", str(exported["network_only"]), *frames, "--out", str(tmp_path / "b.txt"))
    assert proc.returncode == 2 and "not a network + tracker file" in proc.stderr
    existing = tmp_path / "c.txt"
    existing.write_text("mine\n")
    proc = run_program(program, "--model", str(exported["model"]), *frames, "--out", str(existing))
    assert proc.returncode == 2 and "exists; pass --overwrite" in proc.stderr and existing.read_text() == "mine\n"
    proc = run_program(program, "--model", str(exported["model"]), "--frames", str(tmp_path), "--out", str(tmp_path / "d.txt"))
    assert proc.returncode == 2 and "no .png/.jpg/.jpeg files" in proc.stderr
    proc = run_program(program, "--model", str(exported["model"]), *frames, "--out", str(tmp_path / "e.txt"), "--threads", "0")
    assert proc.returncode == 2 and "--threads 0: expected a positive integer" in proc.stderr
    assert not any((tmp_path / n).exists() for n in ("a.txt", "b.txt", "d.txt", "e.txt"))
