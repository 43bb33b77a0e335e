"""bench/classic_speed.py and bench/classic_diagnose.py run the classic stages through
segtrack.classic.regions.RegionFinder, the path ``segtrack track --method classic`` runs: their
outputs agree with it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from bench_module import load_bench

from segtrack.classic import track_classic_source
from segtrack.data import CAR, PEDESTRIAN
from segtrack.data.mots_txt import read_mots_txt
from segtrack.data.seqmap import read_seqmap
from segtrack.synth import generate_procedural

@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    # Two sequences of the demo's generator at its size, 12 frames each.
    return generate_procedural(tmp_path_factory.mktemp("bench_classic") / "data", sequences=2, val_sequences=1, frames=12)


@pytest.mark.parametrize("colour", [False, True])
def test_diagnose_sorts_every_object_once_and_finds_what_segtrack_track_finds(dataset: Path, tmp_path: Path, colour: bool):
    diagnose = load_bench("classic_diagnose")
    seqmap = dataset / "seqmaps" / "train.seqmap"
    report = tmp_path / "diag.json"
    assert diagnose.main(["--root", str(dataset), "--seqmap", str(seqmap), "--json", str(report),
                          "--set", f"colour_split.enabled={str(colour).lower()}"]) == 0
    counts = json.loads(report.read_text())["all"]
    (entry,) = read_seqmap(seqmap)
    truth = [o for o in read_mots_txt(dataset / "instances_txt" / f"{entry.name}.txt").objects() if o.class_id in (CAR, PEDESTRIAN)]
    assert truth
    assert sum(counts.get(k, 0) for k in diagnose.MISS_KINDS) == len(truth)
    # Its tracker outputs are segtrack track's: as many masks as the txt has lines, matched or not.
    out = tmp_path / "tracks"
    track_classic_source(dataset, out, {"colour_split": {"enabled": colour}}, write_video=False, progress=False, seqmap=seqmap)
    written = list(read_mots_txt(out / f"{entry.name}.txt").objects())
    found = counts.get("found", 0) + counts.get("wrong class", 0)
    assert found + sum(counts.get(k, 0) for k in diagnose.FP_KINDS) == len(written)


def test_speed_reports_every_stage_and_the_ratio_to_a_baseline_run(car_video: Path, capsys: pytest.CaptureFixture[str]):
    speed = load_bench("classic_speed")
    assert speed.main(["--video", str(car_video), "--frames", "40", "--json", "--set", "colour_split.enabled=true",
                       "--baseline-set", "colour_split.enabled=false"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["frames"] == 40 and result["size"] == [432, 768]
    assert {"decode", "background", "blobs", "split", "tracker", "txt", "overlay"} <= set(result["ms_per_frame"])
    assert all(v >= 0 for v in result["ms_per_frame"].values())
    assert result["tracks"] >= 1 and result["baseline"]["tracks"] >= 1
    assert result["baseline"]["overrides"] == ["colour_split.enabled=false"] and result["baseline"]["speed_ratio"] > 0
