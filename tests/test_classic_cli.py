"""``segtrack track --method classic``: every source kind, --seqmap, --max-frames, --config, and its errors."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from segtrack.cli import main
from segtrack.data.mots_txt import read_mots_txt
from segtrack.data.seqmap import read_seqmap
from segtrack.synth import generate_procedural


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return generate_procedural(tmp_path_factory.mktemp("proc") / "data", sequences=3, frames=8, height=64, width=128, seed=0,
                               val_sequences=2)


def test_dataset_root_with_seqmap_and_max_frames(dataset, tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["track", "--method", "classic", "--source", str(dataset), "--seqmap", str(dataset / "seqmaps" / "val.seqmap"),
               "--out", str(out), "--max-frames", "5", "--no-video", "--quiet"])
    assert rc == 0
    assert "wrote" in capsys.readouterr().out
    names = [e.name for e in read_seqmap(dataset / "seqmaps" / "val.seqmap")]
    assert sorted(p.stem for p in out.glob("*.txt")) == sorted(names)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["method"] == "classic" and summary["frames"] == 5 * len(names)
    assert [(e.name, e.first_frame, e.last_frame) for e in read_seqmap(out / "run.seqmap")] == [(n, 0, 4) for n in names]
    for name in names:
        seq = read_mots_txt(out / f"{name}.txt")
        assert all(f < 5 for f in seq.frames)


def test_video_and_image_folder_sources_with_a_config(dataset, tmp_path):
    frames = sorted((dataset / "image_02" / "0002").glob("*.png"))
    video = tmp_path / "clip.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (128, 64))
    for p in frames:
        writer.write(cv2.imread(str(p)))
    writer.release()
    config = tmp_path / "classic.yaml"
    config.write_text("tracker:\n  association: hungarian\n  mean_shift: false\n")
    for source, name in ((video, "clip"), (dataset / "image_02" / "0002", "0002")):
        out = tmp_path / f"out_{name}"
        assert main(["track", "--method", "classic", "--source", str(source), "--out", str(out), "--config", str(config), "--quiet"]) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["config"]["tracker"]["association"] == "hungarian"
        assert summary["sequences"][name]["frames"] == len(frames)
        assert (out / f"{name}.txt").is_file() and (out / f"{name}_overlay.mp4").is_file()


@pytest.mark.parametrize(
    "extra,message",
    [
        (["--checkpoint", "model.ckpt"], "--method classic takes no --checkpoint"),
        (["--window", "4"], "--method classic takes no --window"),
    ],
)
def test_classic_refuses_network_options(dataset, tmp_path, capsys, extra, message):
    rc = main(["track", "--method", "classic", "--source", str(dataset / "image_02" / "0002"), "--out", str(tmp_path / "o"), *extra])
    assert rc == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_network_needs_a_checkpoint_and_classic_a_valid_config(dataset, tmp_path, capsys):
    assert main(["track", "--source", str(dataset / "image_02" / "0002"), "--out", str(tmp_path / "o")]) == 2
    assert "--checkpoint" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("tracker:\n  n_init: zero\n")
    rc = main(["track", "--method", "classic", "--source", str(dataset / "image_02" / "0002"), "--out", str(tmp_path / "o"),
               "--config", str(bad)])
    assert rc == 2
    err = capsys.readouterr().err
    assert f"{bad}: tracker.n_init: expected an integer" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()
