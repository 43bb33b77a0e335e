"""`segtrack <command> --help` stays light; the run options are the same for track and run_exported."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from segtrack.cli import build_parser
from segtrack.deploy.run_exported import build_parser as runner_parser

REPO = Path(__file__).resolve().parents[1]

# Declares every command's options (what `--help` does) and lists the heavy modules that loaded.
CHILD = """
import json, sys
from segtrack.cli import COMMANDS, build_parser
loaded = {}
for name in COMMANDS:
    if name == "tune":  # its candidate defaults live in segtrack.inference.tune (imports torch)
        continue
    build_parser(name)
    loaded[name] = sorted(m for m in ("torch", "lightning") if m in sys.modules)
print(json.dumps(loaded))
"""


def test_declaring_the_commands_imports_no_torch() -> None:
    proc = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    loaded = json.loads(proc.stdout)
    assert "track" in loaded and "export" in loaded and "demo" in loaded
    assert {name: mods for name, mods in loaded.items() if mods} == {}


@pytest.mark.parametrize("flag", ["--quiet", "--no-progress"])
def test_progress_switch_has_both_names_in_both_runners(flag: str) -> None:
    track = build_parser("track").parse_args(["track", "--checkpoint", "c.ckpt", "--source", "v.mp4", "--out", "o", flag])
    runner = runner_parser().parse_args(["--model", "m.pt", "--source", "v.mp4", "--out", "o", flag])
    assert track.quiet is True and runner.quiet is True


def test_track_and_run_exported_share_their_run_options() -> None:
    def options(parser) -> set[str]:
        return {s for a in parser._actions for s in a.option_strings}

    track = build_parser("track")._subparsers._group_actions[0].choices["track"]
    shared = options(track) & options(runner_parser())
    expected = {"--source", "--out", "--tracker", "--seqmap", "--window", "--keep", "--device", "--png", "--no-video",
                "--trajectories", "--overwrite", "--max-frames", "--quiet", "--no-progress", "--strict", "-h", "--help"}
    assert shared == expected
    assert options(track) - shared == {"--checkpoint", "--half", "--input-size", "--method", "--config", "--geometry", "--poses",
                                       "--geometry-config", "--right-source"}
    assert options(runner_parser()) - shared == {"--model"}
