"""Tracker tuning (segtrack.inference.tune, `segtrack tune`) on labelled sequences."""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np
import pytest
import torch

from segtrack.cli import main
from segtrack.data import CAR, MotsObject, encode_mask, write_mots_txt
from segtrack.inference.tune import collect_detections, tune_tracker
from segtrack.pipeline import LoadedNetwork, StreamOptions
from segtrack.synth import generate_procedural
from segtrack.tracking import TrackerConfig
from test_inference_runner import LOW_TRACKER, FakeConfig, save_checkpoint, square_mask, tiny_config, write_square_folder


class SquareWithClutterNet(torch.nn.Module):
    """The true square (score 0.9, embedding = its x position / 10, so it drifts 0.3 per frame)
    and a false positive in the top-left corner (score 0.6) in every frame."""

    def stream(self, images: torch.Tensor, state: list[torch.Tensor], keep: int):
        dets = []
        for img in images:
            mask = img[0] > 0.5
            ys, xs = torch.nonzero(mask, as_tuple=True)
            box = torch.stack([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]).float()
            clutter = torch.zeros_like(img[0])
            clutter[0:8, 0:8] = 1.0
            emb = torch.zeros(2, 8)
            emb[0, 0] = float(xs.min()) / 10.0
            emb[1, 1] = 5.0
            dets.append({
                "boxes": torch.stack([box, torch.tensor([0.0, 0.0, 8.0, 8.0])]),
                "labels": torch.tensor([1, 1]),
                "scores": torch.tensor([0.9, 0.6]),
                "masks": torch.stack([mask.float(), clutter])[:, None],
                "embeddings": emb,
            })
        return dets, []


class OccludedPairNet(torch.nn.Module):
    """Two cars whose box-filling masks overlap: a far one (rows 4-16, score 0.95) behind a near one
    lower in the frame (rows 12-28, score 0.9); what is annotated is the far car's visible part."""

    FAR, NEAR = (10, 4, 40, 16), (24, 12, 56, 28)

    def stream(self, images: torch.Tensor, state: list[torch.Tensor], keep: int):
        dets = []
        for img in images:
            masks = torch.zeros(2, 1, img.shape[1], img.shape[2])
            for k, (x1, y1, x2, y2) in enumerate((self.FAR, self.NEAR)):
                masks[k, 0, y1:y2, x1:x2] = 1.0
            dets.append({"boxes": torch.tensor([self.FAR, self.NEAR], dtype=torch.float32), "labels": torch.tensor([1, 1]),
                         "scores": torch.tensor([0.95, 0.9]), "masks": masks, "embeddings": torch.eye(2, 8) * 5.0})
        return dets, []


def test_tuning_picks_the_overlap_priority_that_matches_the_occlusion(tmp_path: Path) -> None:
    from test_inference_runner import H, W

    root = tmp_path / "ds"
    write_square_folder(root / "image_02" / "0000", range(5))
    far, near = np.zeros((H, W), np.uint8), np.zeros((H, W), np.uint8)
    x1, y1, x2, y2 = OccludedPairNet.NEAR
    near[y1:y2, x1:x2] = 1
    x1, y1, x2, y2 = OccludedPairNet.FAR
    far[y1:y2, x1:x2] = 1
    far[near > 0] = 0  # the near car hides part of the far one
    (root / "instances_txt").mkdir(parents=True)
    write_mots_txt(root / "instances_txt" / "0000.txt",
                   [MotsObject(f, 1000 + k, CAR, H, W, encode_mask(m)) for f in range(5) for k, m in ((1, far), (2, near))])
    collector = collect_detections(LoadedNetwork(OccludedPairNet(), FakeConfig(temporal="none")), root, stream=StreamOptions(window=5))
    base = TrackerConfig.from_dict(LOW_TRACKER)
    result = tune_tracker(collector, root, base, thresholds=[], distances=[], overlap_priorities=["score", "nearest"])
    trials = {t["value"]: t for t in result.trials if t["option"] == "overlap_priority"}
    assert set(trials) == {"score", "nearest"} and {t["class"] for t in trials.values()} == {"all"}
    assert result.config.overlap_priority == "nearest"
    assert trials["nearest"]["sMOTSA"] > trials["score"]["sMOTSA"]
    assert result.after["car"] == pytest.approx(100.0) and result.before["car"] < 100.0
    with pytest.raises(ValueError, match="overlap_priorities must be some of"):
        tune_tracker(collector, root, base, overlap_priorities=["depth"])


def write_labelled_squares(root: Path, sequences: dict[str, int]) -> Path:
    for name, frames in sequences.items():
        write_square_folder(root / "image_02" / name, range(frames))
        objects = [MotsObject(f, 1001, CAR, square_mask(f).shape[0], square_mask(f).shape[1],
                              encode_mask(square_mask(f).astype(np.uint8))) for f in range(frames)]
        (root / "instances_txt").mkdir(parents=True, exist_ok=True)
        write_mots_txt(root / "instances_txt" / f"{name}.txt", objects)
    return root


def test_tuning_drops_the_false_positives_and_keeps_the_track_together(tmp_path: Path) -> None:
    root = write_labelled_squares(tmp_path / "ds", {"0000": 10, "0001": 8})
    collector = collect_detections(LoadedNetwork(SquareWithClutterNet(), FakeConfig(temporal="none")), root, stream=StreamOptions(window=4))
    assert len(collector) == 18
    base = TrackerConfig.from_dict(LOW_TRACKER)  # threshold 0: the clutter becomes a false track
    base.classes[CAR].max_embedding_distance = 0.1  # below the 0.3 drift: a new id every frame
    result = tune_tracker(collector, root, base, thresholds=[0.3, 0.75, 0.95], distances=[0.1, 1.0])
    car = result.config.classes[CAR]
    # 0.95 would drop the true square too; 0.75 keeps it and drops the clutter (0.6)
    assert car.score_threshold == 0.75
    assert car.max_embedding_distance == 1.0
    assert result.after["car"] == pytest.approx(100.0)
    assert result.before["car"] < 0.0  # one FP and one id switch per frame
    options = [(t["class"], t["option"], t["value"]) for t in result.trials]
    assert ("car", "score_threshold", 0.95) in options and ("pedestrian", "max_embedding_distance", 1.0) in options
    at_095 = next(t for t in result.trials if t["class"] == "car" and t["value"] == 0.95)
    assert at_095["TP"] == 0 and at_095["FN"] == 18


class FadingSquareNet(SquareWithClutterNet):
    """SquareWithClutterNet whose true square scores only 0.5 from frame 4 on (x >= 17): an object
    fading into an occlusion. The clutter (0.6) never overlaps it."""

    def stream(self, images: torch.Tensor, state: list[torch.Tensor], keep: int):
        dets, state = super().stream(images, state, keep)
        for d, img in zip(dets, images):
            xs = torch.nonzero(img[0] > 0.5, as_tuple=True)[1]
            if int(xs.min()) >= 17:
                d["scores"] = torch.tensor([0.5, 0.6])
        return dets, state


def test_tuning_turns_on_the_second_association_when_it_recovers_a_fading_track(tmp_path: Path) -> None:
    root = write_labelled_squares(tmp_path / "ds", {"0000": 10})
    collector = collect_detections(LoadedNetwork(FadingSquareNet(), FakeConfig(temporal="none")), root, stream=StreamOptions(window=5))
    base = TrackerConfig.from_dict(LOW_TRACKER)
    base.classes[CAR].score_threshold = 0.75  # keeps the confident square, drops the clutter
    result = tune_tracker(collector, root, base, thresholds=[], distances=[], low_thresholds=[0.4, 0.55, 0.8])
    car = result.config.classes[CAR]
    # 0.4 continues the track through frames 4-9 (the clutter starts no track); 0.55 is above 0.5;
    # 0.8 is above the score threshold (off), so it is not tried
    assert car.low_score_threshold == 0.4
    tried = {t["value"] for t in result.trials if t["class"] == "car" and t["option"] == "low_score_threshold"}
    assert tried == {0.4, 0.55}
    assert result.before["car"] == pytest.approx(40.0, abs=5.0) and result.after["car"] == pytest.approx(100.0)
    with pytest.raises(ValueError, match="low_thresholds must be numbers in"):
        tune_tracker(collector, root, base, low_thresholds=[2.0])


def test_bad_candidates_are_refused(tmp_path: Path) -> None:
    root = write_labelled_squares(tmp_path / "ds", {"0000": 4})
    collector = collect_detections(LoadedNetwork(SquareWithClutterNet(), FakeConfig(temporal="none")), root, stream=StreamOptions(window=4))
    with pytest.raises(ValueError, match="thresholds must be numbers in"):
        tune_tracker(collector, root, TrackerConfig(), thresholds=[1.5])
    with pytest.raises(ValueError, match="distances"):
        tune_tracker(collector, root, TrackerConfig(), distances=[-1.0])


def test_cli_tunes_a_checkpoint_on_procedural_data_and_track_reads_the_yaml(tmp_path: Path, capsys) -> None:
    root = tmp_path / "proc"
    generate_procedural(root, sequences=2, frames=6, height=48, width=80, seed=3)
    ckpt = save_checkpoint(tmp_path / "tiny.ckpt", tiny_config())
    out = tmp_path / "tracker.yaml"
    argv = ["tune", "--checkpoint", str(ckpt), "--root", str(root), "--seqmap", str(root / "seqmaps" / "train.seqmap"),
            "--out", str(out), "--thresholds", "0.0,0.5", "--distances", "1,100", "--window", "3",
            "--overlap-priorities", "score,nearest",
            "--json", str(tmp_path / "trials.json")]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "score_threshold" in printed and f"wrote {out}" in printed and "overlap_priority" in printed
    tuned = TrackerConfig.from_yaml(out)
    assert tuned.classes[CAR].score_threshold in (0.0, 0.5)
    assert out.read_text().startswith("# segtrack tune:")
    assert main(argv) == 2  # exists
    assert "exists" in capsys.readouterr().err
    assert main(["track", "--checkpoint", str(ckpt), "--source", str(root), "--seqmap", str(root / "seqmaps" / "val.seqmap"),
                 "--tracker", str(out), "--out", str(tmp_path / "tracks"), "--no-video", "--quiet", "--window", "3"]) == 0


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--thresholds", "0.5,abc"], "comma-separated numbers"),
        (["--thresholds", "", "--distances", ""], "nothing to tune"),
        (["--overlap-priorities", "score,depth"], "--overlap-priorities: expected some of score,nearest"),
        (["--device", "tpu"], "--device"),
    ],
)
def test_cli_bad_options(tmp_path: Path, capsys, extra: list[str], message: str) -> None:
    ckpt = save_checkpoint(tmp_path / "tiny.ckpt", tiny_config())
    with pytest.raises(SystemExit) if "abc" in extra[-1] else contextlib.nullcontext():
        code = main(["tune", "--checkpoint", str(ckpt), "--root", str(tmp_path), "--out", str(tmp_path / "t.yaml"), *extra])
        assert code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "t.yaml").exists()


def test_missing_checkpoint_is_named(tmp_path: Path, capsys) -> None:
    assert main(["tune", "--checkpoint", str(tmp_path / "nope.ckpt"), "--root", str(tmp_path), "--out", str(tmp_path / "t.yaml")]) == 2
    assert "nope.ckpt" in capsys.readouterr().err


def test_out_over_the_checkpoint_is_refused_even_with_overwrite(tmp_path: Path, capsys) -> None:
    ckpt = save_checkpoint(tmp_path / "tiny.ckpt", tiny_config())
    before = ckpt.read_bytes()
    assert main(["tune", "--checkpoint", str(ckpt), "--root", str(tmp_path), "--out", str(ckpt), "--overwrite"]) == 2
    assert "--out" in (err := capsys.readouterr().err) and "is the input" in err
    assert ckpt.read_bytes() == before
