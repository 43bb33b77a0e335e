"""A video cut short (the first 30% of the real video's bytes) is reported as an early end, not as
success with a few "corrupt" frames: in the source, in summary.json, on the console, and
``--strict`` makes ``segtrack track``, ``infer.py`` and ``run_exported`` exit with status 1."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from segtrack.cli import main
from segtrack.deploy import ExportOptions, export_checkpoint
from segtrack.deploy.run_exported import main as run_exported_main
from segtrack.inference.sources import EarlyEnd, VideoSource
from test_export_module import save_checkpoint, tiny_config

REPO = Path(__file__).resolve().parents[1]
# The real video: 768x432, 377 frames in its MP4 index; its first 30% of bytes decode to frames 0..115.
EXPECTED, READ = 377, 116
WARNING = "the video ends early: decoding stopped after frame 115; 116 of 377 frames read, 261 lost"


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory, car_video: Path) -> dict:
    folder = tmp_path_factory.mktemp("truncated")
    cut = folder / "car-detection.mp4"
    data = car_video.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.3)])
    ckpt = save_checkpoint(folder / "tiny.ckpt", tiny_config(min_size=48, max_size=96))
    model = folder / "model.pt"
    export_checkpoint(ckpt, model, ExportOptions(window=4))
    return {"video": cut, "ckpt": ckpt, "model": model}


def test_source_reports_where_the_cut_video_stopped(setup: dict) -> None:
    src = VideoSource(setup["video"])
    assert src.expected_frames() == EXPECTED  # the MP4 index survives at the start of the file
    assert [f.index for f in src] == list(range(READ))
    # The run of failed reads after frame 115 is where decoding stopped, not 25 corrupt frames.
    assert src.corrupt == []
    assert src.ended_early == EarlyEnd(last_frame_read=115, expected=EXPECTED, lost=EXPECTED - READ)


def check_summary(out: Path) -> None:
    seq = json.loads((out / "summary.json").read_text())["sequences"]["car-detection"]
    assert (seq["frames"], seq["frames_expected"], seq["frames_lost"]) == (READ, EXPECTED, EXPECTED - READ)
    assert seq["ended_early"] == {"last_frame_read": 115, "expected": EXPECTED, "lost": EXPECTED - READ}
    assert seq["skipped_frames"] == []


def test_track_warns_and_strict_exits_1_after_writing(setup: dict, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "out"
    base = ["track", "--checkpoint", str(setup["ckpt"]), "--source", str(setup["video"]), "--out", str(out), "--no-video", "--quiet"]
    assert main(base) == 0
    captured = capsys.readouterr()
    assert f"{READ} frames" in captured.out and "corrupt" not in captured.out
    assert captured.err.splitlines() == [f"warning: {setup['video']}: {WARNING}"]
    check_summary(out)

    assert main([*base, "--overwrite", "--strict"]) == 1
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [
        f"warning: {setup['video']}: {WARNING}",
        f"segtrack track: error: --strict: 261 frame(s) of {setup['video']} lost (outputs written, see summary.json)",
    ]
    # --strict publishes the outputs, then fails: the frames read are tracked at their true indices.
    check_summary(out)
    lines = (out / "car-detection.txt").read_text().splitlines()
    assert lines and max(int(line.split()[0]) for line in lines) <= 115


def test_strict_on_a_complete_video_exits_0(setup: dict, car_video: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "out"
    rc = main(["track", "--checkpoint", str(setup["ckpt"]), "--source", str(car_video), "--out", str(out), "--max-frames", "12",
               "--no-video", "--quiet", "--strict"])
    assert rc == 0 and capsys.readouterr().err == ""
    seq = json.loads((out / "summary.json").read_text())["sequences"]["car-detection"]
    assert (seq["frames"], seq["frames_lost"], seq["ended_early"]) == (12, 0, None)


def test_run_exported_strict(setup: dict, car_video: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    # A shorter cut (10% of the bytes) keeps this run brief; the numbers come from the source.
    cut = tmp_path / "car-detection.mp4"
    data = car_video.read_bytes()
    cut.write_bytes(data[: len(data) // 10])
    src = VideoSource(cut)
    read = len(list(src))
    assert src.ended_early is not None and src.ended_early.expected == EXPECTED and read < EXPECTED // 5
    out = tmp_path / "out"
    rc = run_exported_main(["--model", str(setup["model"]), "--source", str(cut), "--out", str(out), "--no-video", "--quiet", "--strict"])
    assert rc == 1
    assert capsys.readouterr().err.splitlines() == [
        src.ended_early.warning(cut, read),
        f"run_exported: error: --strict: {EXPECTED - read} frame(s) of {cut} lost (outputs written, see summary.json)",
    ]
    seq = json.loads((out / "summary.json").read_text())["sequences"]["car-detection"]
    assert (seq["frames"], seq["frames_lost"], seq["ended_early"]) == (read, EXPECTED - read, src.ended_early._asdict())


def test_infer_py_passes_strict_through(setup: dict) -> None:
    # infer.py is `segtrack track`: the flag and its help come from the same parser.
    proc = subprocess.run([sys.executable, str(REPO / "infer.py"), "--help"], capture_output=True, text=True, timeout=120)
    text = " ".join(proc.stdout.split())  # argparse wraps help by the longest option: compare the words
    assert proc.returncode == 0 and "--strict" in text and "outputs are still written" in text
