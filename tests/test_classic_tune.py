"""``segtrack tune --method classic``: coordinate ascent over the classic tracker's knobs on procedural sequences."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from segtrack.classic import ClassicConfig
from segtrack.classic.tune import objective, sweep, with_value
from segtrack.cli import main
from segtrack.synth import generate_procedural


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    # Two short sequences of the demo's generator (the demo's size, fewer frames).
    return generate_procedural(tmp_path_factory.mktemp("classic_tune") / "data", sequences=2, val_sequences=1, frames=8)


def test_cli_writes_the_best_yaml_and_every_trial(data, tmp_path, capsys):
    out, trials = tmp_path / "classic.yaml", tmp_path / "trials.json"
    argv = ["tune", "--method", "classic", "--root", str(data), "--seqmap", str(data / "seqmaps" / "train.seqmap"),
            "--out", str(out), "--json", str(trials), "--grid", "tracker.n_init=1,2", "--grid", "split.enabled=false,true"]
    assert main(argv) == 0
    chosen = ClassicConfig.from_yaml(out)  # a valid classic config, loadable by segtrack track --method classic
    record = json.loads(trials.read_text())
    assert [t["trial"] for t in record["trials"]] == ["start", "tracker.n_init=1", "tracker.n_init=2",
                                                      "split.enabled=False", "split.enabled=True"]
    # The chosen objective is the best of the trials, and no lower than the start.
    assert record["objective"] == max(t["objective"] for t in record["trials"]) >= record["start"]
    assert chosen.to_dict() == ClassicConfig.from_dict(record["config"]).to_dict()
    assert "mean of car and pedestrian sMOTSA" in out.read_text().splitlines()[1]
    assert f"wrote {out}" in capsys.readouterr().out
    # Refused over an existing file without --overwrite.
    assert main(argv) == 2


def test_sweep_keeps_a_value_only_when_it_beats_the_score(data):
    seqmap = data / "seqmaps" / "train.seqmap"
    # min_area far above any object: nothing is found, so that value can never be kept.
    result = sweep(data, seqmap, {}, {"blobs.min_area": [40, 100000]})
    scores = {t["trial"]: t["objective"] for t in result.trials}
    assert scores["blobs.min_area=100000"] <= 0.0 < scores["start"]
    assert result.config.get("blobs", {}).get("min_area", 40) == 40
    assert result.objective == max(scores.values())


@pytest.mark.parametrize(
    "extra,message",
    [
        (["--checkpoint", "x.ckpt"], "--checkpoint: network options"),
        (["--thresholds", "0.5"], "--thresholds: network options"),
        (["--grid", "tracker.n_init"], "--grid tracker.n_init: expected SECTION.KEY=V1,V2"),
        (["--grid", "tracker.n_iint=1,2"], "tracker.n_iint: unknown key"),
        (["--grid", "tracker.association=greedy"], "tracker.association: expected one of"),
    ],
)
def test_bad_classic_tune_arguments_name_the_option(data, tmp_path, capsys, extra, message):
    out = tmp_path / "t.yaml"
    assert main(["tune", "--method", "classic", "--root", str(data), "--out", str(out), *extra]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_network_tune_still_needs_a_checkpoint(tmp_path, capsys):
    assert main(["tune", "--root", str(tmp_path), "--out", str(tmp_path / "t.yaml")]) == 2
    assert "--checkpoint is required" in capsys.readouterr().err


def test_helpers():
    assert with_value({"tracker": {"n_init": 2}}, "tracker.keep_alive", 3) == {"tracker": {"n_init": 2, "keep_alive": 3}}
    with pytest.raises(ValueError, match="expected SECTION.KEY"):
        with_value({}, "n_init", 1)
    assert objective({"car": {"sMOTSA": 10.0}, "pedestrian": {"sMOTSA": 30.0}}) == 20.0
