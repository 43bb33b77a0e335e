"""bench/stage_profile.py at a tiny size on the CPU, and the Python parts of bench/gpu_check.sh
(train_speed.py, gpu_report.py compare/assemble) on the CPU; gpu_check.sh parses with bash -n."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
from bench_module import load_bench
import yaml

from segtrack.synth import generate_procedural

REPO = Path(__file__).resolve().parents[1]
BENCH = REPO / "bench"




stage_profile = load_bench("stage_profile")
train_speed = load_bench("train_speed")
gpu_report = load_bench("gpu_report")


def test_stage_profile_reports_every_stage_of_both_configs_and_totals_are_their_sums(
    car_video: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["--height", "64", "--width", "128", "--window", "2", "--reps", "1", "--warmup", "0",
            "--rois", "4", "--detections", "4", "--video", str(car_video), "--json"]
    assert stage_profile.main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["input"] == [2, 64, 128]
    assert result["source_size"] == [432, 768]  # the video's own size: tracker and writers run there
    assert list(result["configs"]) == ["cfg1", "cfg9"]
    for name, stages in result["configs"].items():
        assert list(stages) == list(stage_profile.STAGES), name
        for stage, ms in stages.items():
            assert math.isfinite(ms) and ms >= 0.0, (name, stage, ms)
        assert result["total_ms_per_frame"][name] == pytest.approx(sum(stages.values()), abs=1e-3)
        network = sum(stages[s] for s in stage_profile.NETWORK_STAGES)
        assert result["network_ms_per_frame"][name] == pytest.approx(network, abs=1e-3)
        # the network stages did run: the backbone and heads cannot take zero time
        for stage in ("backbone", "temporal", "rpn", "box_head", "mask_head", "association", "mask_paste"):
            assert stages[stage] > 0.0, (name, stage)
        assert result["objects_written"][name] > 0  # the tracker and writers had objects to handle
    assert result["configs"]["cfg1"]["pono"] == 0.0  # cfg1 has no PONO
    # cfg9's PONO share is a difference of two timings (with vs without PONO): on a loaded machine
    # it may come out 0 (clamped), so only its range is checked here, never its size.
    assert result["configs"]["cfg9"]["pono"] >= 0.0
    # shipped streaming at T=2: cfg1's conv3d (2 layers) emits 1 frame, cfg9 (stream_overlap 0) both
    assert result["windows"] == {"cfg1": {"window": 2, "keep": 1, "offset": 0}, "cfg9": {"window": 2, "keep": 2, "offset": 0}}
    assert "not_timed_separately" not in result  # every wrapped call exists in the network

    stage_profile.print_table(result)
    table = capsys.readouterr().out
    assert "cfg9/cfg1" in table
    for stage in stage_profile.STAGES:
        assert any(line.startswith(stage) for line in table.splitlines()), stage


def test_stage_profile_refuses_bad_configs_and_half_on_cpu(tmp_path: Path, car_video: Path) -> None:
    video = ["--video", str(car_video)]
    with pytest.raises(SystemExit, match="--config nope: neither a Table-3 name"):
        stage_profile.measure(stage_profile.parse_args(["--config", "nope", *video]))
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"model": {"init_args": {"network": {"backbone_depth": 7}}}}))
    with pytest.raises(SystemExit, match="bad.yaml: ModelConfig.backbone_depth = 7"):
        stage_profile.measure(stage_profile.parse_args(["--config", str(bad), *video]))
    with pytest.raises(SystemExit, match="--half needs --device cuda"):
        stage_profile.measure(stage_profile.parse_args(["--half", *video]))


def test_stage_profile_reads_a_training_config_file() -> None:
    name, cfg = stage_profile.load_config(str(REPO / "configs" / "kitti_mots" / "table3_cfg9.yaml"))
    assert name == "table3_cfg9"
    assert cfg.temporal == "bilstm" and cfg.association_source == "mask" and cfg.pono_stages == [1, 2, 3, 4]


def test_gpu_check_script_parses() -> None:
    done = subprocess.run(["bash", "-n", str(BENCH / "gpu_check.sh")], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


TINY_TRAIN = [
    "--model.init_args.network.base_width", "8",
    "--model.init_args.network.temporal_hidden", "8",
    "--model.init_args.network.mask_head_channels", "8",
    "--model.init_args.network.rpn_pre_nms_top_n_test", "30",
    "--model.init_args.network.rpn_post_nms_top_n_test", "10",
    "--model.init_args.network.detections_per_img", "5",
    # a 2-step network scores every box below the default 0.05: keep them, so there are tracks to compare
    "--model.init_args.network.box_score_thresh", "0.0",
    "--data.init_args.window", "2",
    "--data.init_args.num_workers", "0",
    "--data.init_args.generate_procedural", "null",
    "--trainer.accelerator", "cpu", "--trainer.devices", "1",
    "--trainer.logger", "false",
]


def test_gpu_check_python_parts_on_cpu(tmp_path: Path, car_video: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # train_speed.py: 2 steps of a tiny demo-config network on the CPU
    root = generate_procedural(tmp_path / "proc", sequences=2, frames=5, height=64, width=96)
    result_file = tmp_path / "speed.json"
    argv = ["--out", str(result_file), "--warmup-steps", "1", "--", "fit", "--config", str(REPO / "configs" / "demo.yaml"),
            *TINY_TRAIN, "--data.init_args.root", str(root), "--trainer.max_steps", "2",
            "--checkpoint_root", str(tmp_path / "ckpt"), "--run_name", "tiny"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert train_speed.main(argv) == 0
    speed = json.loads(result_file.read_text())
    assert speed == json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert speed["device"] == "cpu" and speed["batches"] == 2 and speed["global_step"] == 2
    assert speed["timed_batches"] == 1
    assert speed["steps_per_s"] > 0 and speed["s_per_step"] == pytest.approx(1.0 / speed["steps_per_s"])
    assert speed["peak_gpu_memory_mib"] is None and speed["peak_rss_mib"] > 0
    ckpt = tmp_path / "ckpt" / "tiny" / "last.ckpt"
    assert ckpt.is_file()
    assert train_speed.main(["--warmup-steps", "1"]) == 2  # no "--": usage, not a crash

    # infer.py twice over the real video with that checkpoint (fp32 both: the comparison must say equal)
    tracker = tmp_path / "tracker.yaml"
    tracker.write_text(yaml.safe_dump({"classes": {"car": {"score_threshold": 0.0}, "pedestrian": {"score_threshold": 0.0}}}))
    outs = []
    for name in ("a", "b"):
        out = tmp_path / name
        done = subprocess.run([sys.executable, str(REPO / "infer.py"), "--checkpoint", str(ckpt), "--source", str(car_video),
                               "--out", str(out), "--max-frames", "4", "--tracker", str(tracker), "--quiet", "--no-video"],
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]
        outs.append(out)
    same = gpu_report.compare(outs[0], outs[1])
    assert same["reference_lines"] > 0 and not same["vacuous"]
    assert same["identical_line_fraction"] == 1.0 and same["equal_within_tolerance"]
    assert same["frames"] == 4 and same["candidate_fps"] > 0
    # drop a third of the candidate's lines: the fraction follows, and the check fails
    txt = next(outs[1].glob("*.txt"))
    lines = txt.read_text().splitlines()
    kept = lines[: len(lines) - len(lines) // 3 - 1]
    txt.write_text("".join(line + "\n" for line in kept))
    worse = gpu_report.compare(outs[0], outs[1])
    assert worse["identical_line_fraction"] == pytest.approx(len(kept) / len(lines))
    assert not worse["equal_within_tolerance"]

    # assemble: a good part, a part that timed out, one that printed no JSON; meta at the top
    work = tmp_path / "work"
    (work / "parts").mkdir(parents=True)
    (work / "meta.json").write_text(json.dumps({"gpu_check": {"device": "cpu"}}))
    shutil.copy(result_file, work / "parts" / "train_cfg9.json")
    (work / "parts" / "train_cfg9.rc").write_text("0\n")
    (work / "parts" / "infer_fp16.rc").write_text("124\n")
    (work / "parts" / "infer_fp16.err").write_text("loading\nstill running frame 300\n")
    (work / "parts" / "export.rc").write_text("0\n")
    (work / "parts" / "export.json").write_text("exported model.pt\n")
    (work / "parts" / "compare_fp16.rc").write_text("125\n")
    (work / "parts" / "compare_fp16.err").write_text("not compared: infer_fp16 has no output\n")
    (work / "parts" / "model_speed_fp32.rc").write_text("0\n")
    (work / "parts" / "model_speed_fp32.json").write_text('warning: something\n{"input": [4, 8, 8]}\n')
    report = gpu_report.assemble(work)
    assert report["gpu_check"] == {"device": "cpu"}
    assert report["train_cfg9"] == speed
    assert report["infer_fp16"] == {"error": "timed out (timeout stopped it): still running frame 300"}
    assert report["export"] == {"error": "exit 0 but no JSON object on stdout"}
    assert report["compare_fp16"] == {"error": "not compared: infer_fp16 has no output"}
    assert report["model_speed_fp32"] == {"input": [4, 8, 8]}
