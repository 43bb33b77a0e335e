"""Paths in training configs resolve against the config file, so train.py, infer.py and segtrack
work from any directory; paths on the command line stay relative to the working directory."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from segtrack.training.cli import CONFIG_INPUT_PATHS, _path_sources

REPO = Path(__file__).resolve().parents[1]
TRACKER = "model.init_args.tracker_config"
ROOT = "data.init_args.root"


def _env() -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}


def test_train_py_runs_the_demo_config_from_another_directory(tmp_path: Path) -> None:
    # The README's check, with the dataset made tiny and named relative to the working directory.
    result = subprocess.run(
        [sys.executable, str(REPO / "train.py"), "fit", "--config", str(REPO / "configs" / "demo.yaml"),
         "--trainer.fast_dev_run=true", "--data.init_args.root", "data/proc",
         "--data.init_args.generate_procedural.sequences", "2",
         "--data.init_args.generate_procedural.val_sequences", "1",
         "--data.init_args.generate_procedural.frames", "5",
         "--data.init_args.generate_procedural.height", "64",
         "--data.init_args.generate_procedural.width", "96",
         "--data.init_args.num_workers", "0"],
        cwd=tmp_path, capture_output=True, text=True, env=_env(), timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "max_steps=1` reached" in result.stderr + result.stdout
    # the command line's relative root: under the working directory, not beside the YAML
    assert (tmp_path / "data" / "proc" / "seqmaps" / "val.seqmap").is_file()
    assert not (REPO / "configs" / "data").exists()


def test_shipped_configs_name_files_that_exist_relative_to_themselves() -> None:
    not_training = {"tracker", "geometry", "classic"}  # tracker, road geometry, classic tracker configs
    configs = sorted(p for p in (REPO / "configs").rglob("*.yaml") if not not_training & set(p.relative_to(REPO / "configs").parts))
    assert len(configs) == 11
    for config in configs:
        sources = _path_sources(["fit", "--config", str(config)], Path("/nonexistent-cwd"))
        folder, written = sources[TRACKER]
        assert folder == config.parent and not Path(written).is_absolute()
        assert (folder / written).is_file(), (config, written)
    # the demo's generated dataset goes to <repository>/runs/, wherever train.py runs
    folder, written = _path_sources(["--config", str(REPO / "configs" / "demo.yaml")], Path("/x"))[ROOT]
    assert (folder / written).resolve() == REPO / "runs" / "demo_data"
    replay = _path_sources(["--config", str(REPO / "configs" / "replay_cpu.yaml")], Path("/x"))
    folder, written = replay["data.init_args.generate_replay.annotations_dir"]
    assert (folder / written).resolve() == (REPO.parent / "shared" / "data" / "kitti_mots").resolve()


def test_the_last_assignment_decides_what_a_path_is_relative_to(tmp_path: Path) -> None:
    (tmp_path / "cfg").mkdir()
    base = tmp_path / "cfg" / "base.yaml"
    base.write_text(yaml.safe_dump({"model": {"init_args": {"tracker_config": "t.yaml"}},
                                    "data": {"init_args": {"root": "../data", "generate_replay": {"seqmap": "s.seqmap"}}}}))
    other = tmp_path / "other.yaml"
    other.write_text(yaml.safe_dump({"data": {"root": "here"}}))
    sub = tmp_path / "sub" / "data.yaml"  # a config of the data key alone (--data FILE)
    sub.parent.mkdir()
    sub.write_text(yaml.safe_dump({"class_path": "segtrack.training.MotsDataModule", "init_args": {"root": "r"}}))
    cwd = tmp_path / "work"

    got = _path_sources(["fit", "--config", str(base)], cwd)
    assert got[TRACKER] == (base.parent, "t.yaml") and got[ROOT] == (base.parent, "../data")
    assert got["data.init_args.generate_replay.seqmap"] == (base.parent, "s.seqmap")
    # on the command line after the file: relative to the working directory
    got = _path_sources(["fit", "-c", str(base), "--model.init_args.tracker_config", "mine.yaml", f"{'--data.init_args.root'}=d"], cwd)
    assert TRACKER not in got and ROOT not in got
    assert "data.init_args.generate_replay.seqmap" in got
    # the short form without init_args, a second config file, a sub-config file, inline YAML
    assert TRACKER not in _path_sources(["--config", str(base), "--model.tracker_config", "x"], cwd)
    assert _path_sources(["--config", str(base), "--config", str(other)], cwd)[ROOT] == (tmp_path, "here")
    assert _path_sources(["--config", str(base), "--data", str(sub)], cwd)[ROOT] == (sub.parent, "r")
    assert ROOT not in _path_sources(["--config", str(base), "--data", "{root: inline}"], cwd)
    # before the file: the file's value wins
    assert _path_sources(["--model.init_args.tracker_config", "x", "--config", str(base)], cwd)[TRACKER][1] == "t.yaml"
    assert set(_path_sources(["--config", str(base)], cwd)) <= set(CONFIG_INPUT_PATHS)


def test_yaml_paths_become_absolute_and_command_line_paths_stay_relative(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import warnings

    from segtrack.synth import generate_procedural
    from segtrack.training.cli import SegTrackCLI

    generate_procedural(tmp_path / "work" / "proc", sequences=2, frames=3, height=64, width=96)
    monkeypatch.chdir(tmp_path / "work")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cli = SegTrackCLI(args=["--config", str(REPO / "configs" / "demo.yaml"), "--data.init_args.root", "proc",
                                "--data.init_args.generate_procedural", "null", "--data.init_args.window", "2",
                                "--data.init_args.num_workers", "0", "--trainer.max_steps", "1",
                                "--trainer.limit_val_batches", "0", "--trainer.logger", "false",
                                "--checkpoint_root", "ck"], run=False)
    assert cli.model.hparams["tracker_config"] == str(REPO / "configs" / "tracker" / "default.yaml")
    assert str(cli.datamodule.root) == "proc"  # given on the command line: relative to the cwd
