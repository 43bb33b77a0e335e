"""torch.export (``.pt2``) of the network: exported == eager over a stream of real-video windows (in
a fresh process without segtrack), which part is an ExportedProgram, why the whole network is
not, bad input, metadata, overwrite and damaged files."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from segtrack.deploy.exported_program import (
    ExportedProgramError,
    ProgramFormatError,
    ProgramOptions,
    compare_detections,
    export_exported_program,
    load_exported_program,
)
from segtrack.cli import main
from segtrack.tracking import TrackerConfig

from test_export_module import LOW_TRACKER, save_checkpoint, tiny_config

T, H, W = 2, 64, 96
WINDOWS = 3  # a stream of 3 windows without overlap (keep = T), the state carried between them
TOL = 1e-4


def cfg9_reduced():
    """Table 3 cfg9's structure (FPN, PONO in every stage, Bi-ConvLSTM, vectors from the mask) at CPU-test size."""
    from segtrack.models import TABLE3_CONFIGS

    return TABLE3_CONFIGS["cfg9"].replace(
        backbone_depth=18, base_width=8, norm="group", fpn_channels=16, temporal_hidden=4, fpn_box_head_dim=32,
        mask_head_channels=8, mask_image_detail=True, anchor_sizes=[8, 16, 32, 64, 128],
        rpn_pre_nms_top_n_test=60, rpn_post_nms_top_n_test=20, detections_per_img=6,
    )


def video_frames(video: Path, n: int) -> torch.Tensor:
    """The first ``n`` frames of the real video, RGB, resized to HxW: uint8 [n, 3, H, W]."""
    cap = cv2.VideoCapture(str(video))
    frames = []
    for _ in range(n):
        ok, bgr = cap.read()
        assert ok, f"{video}: fewer than {n} frames"
        rgb = cv2.cvtColor(cv2.resize(bgr, (W, H), interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
        frames.append(torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1))
    cap.release()
    return torch.stack(frames)


@pytest.fixture(scope="module")
def fpn_export(tmp_path_factory: pytest.TempPathFactory) -> dict:
    folder = tmp_path_factory.mktemp("pt2")
    ckpt = save_checkpoint(folder / "cfg9.ckpt", cfg9_reduced())
    report = export_exported_program(ckpt, folder / "model.pt2", ProgramOptions(window=T, height=H, width=W))
    return {"ckpt": ckpt, "model": folder / "model.pt2", "report": report}


@pytest.fixture(scope="module")
def loaded(fpn_export: dict):
    return load_exported_program(fpn_export["model"])


def eager_network(ckpt: Path):
    from segtrack.models.checkpoint import load_network

    return load_network(ckpt)[0]


# The child imports torch and torchvision only: the .pt2 is self-contained.
CHILD = textwrap.dedent(
    """
    import base64, io, json, sys
    import torch, torchvision
    model_path, frames_path, out_path = sys.argv[1:4]
    extra = {"meta.json": "", "tail.torchscript.b64": ""}
    dense = torch.export.load(model_path, extra_files=extra).module()
    meta = json.loads(extra["meta.json"])
    tail = torch.jit.load(io.BytesIO(base64.b64decode(extra["tail.torchscript.b64"])))
    frames = torch.load(frames_path)
    state = [torch.zeros(s) for s in meta["state_shapes"]]
    outputs, T = [], meta["window"]
    with torch.no_grad():
        for start in range(0, frames.shape[0], T):
            padded, features, objectness, deltas, state = dense(frames[start:start + T].float().div(255.0), *state)
            outputs.append(tail(padded, features, objectness, deltas))
    torch.save({"outputs": outputs, "state": list(state)}, out_path)
    print(json.dumps(sorted(m for m in sys.modules if m == "segtrack" or m.startswith("segtrack."))))
    """
)


def test_fresh_process_streams_real_video_like_eager(fpn_export: dict, car_video: Path, tmp_path: Path) -> None:
    frames = video_frames(car_video, T * WINDOWS)
    torch.save(frames, tmp_path / "frames.pt")
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, str(fpn_export["model"]), str(tmp_path / "frames.pt"), str(tmp_path / "out.pt")],
        env={**os.environ, "OMP_NUM_THREADS": "1"}, capture_output=True, text=True, timeout=300, cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == []  # no segtrack module in the child
    child = torch.load(tmp_path / "out.pt")

    net = eager_network(fpn_export["ckpt"])
    state: list[torch.Tensor] = []
    total = 0
    with torch.no_grad():
        for w, exported in enumerate(child["outputs"]):
            eager, state = net.stream(frames[w * T : (w + 1) * T].float().div(255.0), state, T)
            worst, count = compare_detections(eager, exported)
            assert worst <= TOL
            total += count
    assert total > 0
    assert len(state) == len(child["state"]) == 10  # (h, c) of the forward direction on 5 FPN levels
    for a, b in zip(state, child["state"]):
        assert (a - b).abs().max().item() <= TOL


def test_loaded_model_carries_state(loaded, car_video: Path) -> None:
    model, meta = loaded
    frames = video_frames(car_video, 2 * T)
    with torch.no_grad():
        first, state = model.stream(frames[:T], [], T)
        again, _ = model(frames[:T].float() / 255.0, [], T)  # float input == uint8 input
        fresh, _ = model.stream(frames[T:], [], T)
        carried, _ = model.stream(frames[T:], state, T)
    assert compare_detections(first, again)[0] == 0.0
    assert len(state) == meta["num_state"] == 10
    # the carried state changes the second window's output: the recurrent state is really used
    assert any(a["scores"].shape != b["scores"].shape or not torch.equal(a["scores"], b["scores"])
               for a, b in zip(fresh, carried))


def test_which_part_is_an_exported_program(loaded, fpn_export: dict) -> None:
    model, meta = loaded
    targets = {str(node.target) for node in model.program.graph.nodes if node.op == "call_function"}
    assert any("conv2d" in t for t in targets)  # backbone, temporal module, RPN head
    assert not any("nms" in t or "roi_align" in t for t in targets)  # value-dependent: in the tail
    tail_graph = str(model.tail.inlined_graph)  # forward with every method it calls inlined
    assert "torchvision::nms" in tail_graph and "torchvision::roi_align" in tail_graph
    assert meta["parts"]["exported_program"].startswith("normalise/resize/pad, backbone, temporal module")
    assert fpn_export["report"]["exported"] == meta["parts"]["exported_program"]


def test_whole_network_is_blocked_by_proposal_filtering() -> None:
    """The documented reason the whole ``stream`` is not one ExportedProgram (docs/deploy.md)."""
    from segtrack.models import build_model

    torch.manual_seed(0)
    net = build_model(cfg9_reduced()).eval()

    class Whole(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.net = net

        def forward(self, frames: torch.Tensor):
            return self.net.stream(frames, [], T)

    with pytest.raises(Exception, match="Could not guard on data-dependent expression") as info:
        with torch.no_grad():
            torch.export.export(Whole(), (torch.rand(T, 3, H, W),))
    assert "_batched_nms_coordinate_trick" in str(info.value)  # torchvision's batched_nms after filtering


def test_c4_layout_with_overlapping_windows(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """Track R-CNN's C4 layout, keep = T/2 (a Bi-ConvLSTM without stream_overlap), exported by
    ``segtrack export --format exported-program``: verified on export."""
    ckpt = save_checkpoint(tmp_path / "c4.ckpt", tiny_config())
    rc = main(["export", "--checkpoint", str(ckpt), "--out", str(tmp_path / "c4.pt2"), "--format", "exported-program",
               "--window", "4", "--height", "48", "--width", "72"])
    printed = capsys.readouterr().out
    assert rc == 0 and "exported program, window 4 (keep 2), input 48x72, float32; verified:" in printed
    _, meta = load_exported_program(tmp_path / "c4.pt2")
    report = {"metadata": meta, "verify": {"detections": int(printed.split("verified: ")[1].split()[0]),
                                           "max_abs_diff": float(printed.rsplit("= ", 1)[1])}}
    assert (meta["window"], meta["keep"], meta["num_state"], meta["level_names"]) == (4, 2, 2, ["0"])
    assert report["verify"]["detections"] > 0 and report["verify"]["max_abs_diff"] <= TOL
    model, _ = load_exported_program(tmp_path / "c4.pt2")
    with pytest.raises(ValueError, match="exported with keep=2; got keep=4"):
        model.stream(torch.zeros(4, 3, 48, 72, dtype=torch.uint8), [], 4)


def test_metadata(fpn_export: dict, loaded) -> None:
    _, meta = loaded
    assert meta == json.loads(json.dumps(fpn_export["report"]["metadata"], default=str))
    assert (meta["format"], meta["format_version"]) == ("segtrack-exported-program", 1)
    assert (meta["window"], meta["keep"], meta["input_size"], meta["dtype"]) == (T, T, [H, W], "float32")
    assert meta["state_shapes"][0] == [1, 4, H // 4, W // 4] and len(meta["state_shapes"]) == 10
    assert meta["tracker"] == TrackerConfig.from_dict(LOW_TRACKER).to_dict()
    assert meta["model_config"] == cfg9_reduced().to_dict()
    assert meta["torch_version"] == torch.__version__
    check = fpn_export["report"]["verify"]
    assert check["detections"] > 0 and check["max_abs_diff"] <= check["tolerance"] == TOL


@pytest.mark.parametrize(
    "frames, state, keep, message",
    [
        (torch.zeros(T + 1, 3, H, W, dtype=torch.uint8), [], T, r"frames must be \[T, 3, H, W\] = \[2, 3, 64, 96\]"),
        (torch.zeros(T, 3, H, W - 8, dtype=torch.uint8), [], T, r"got \[2, 3, 64, 88\]"),
        (torch.zeros(T, 3, H, W, dtype=torch.int64), [], T, "must be uint8 or float32; got torch.int64"),
        (torch.zeros(T, 3, H, W, dtype=torch.uint8), [], 1, f"exported with keep={T}; got keep=1"),
        (torch.zeros(T, 3, H, W, dtype=torch.uint8), [torch.zeros(1, 4, 16, 24)], T, "state must be \\[\\] .* the 10 tensors"),
    ],
    ids=["window", "size", "dtype", "keep", "state"],
)
def test_bad_input_gives_clear_error(loaded, frames, state, keep, message: str) -> None:
    with pytest.raises(ValueError, match="segtrack exported program: .*" + message):
        loaded[0].stream(frames, state, keep)


def test_never_replaces_without_overwrite_and_bad_options(fpn_export: dict, tmp_path: Path) -> None:
    out = tmp_path / "user.pt2"
    out.write_bytes(b"a user's file")
    with pytest.raises(FileExistsError, match="exists; pass --overwrite"):
        export_exported_program(fpn_export["ckpt"], out, ProgramOptions(window=T, height=H, width=W))
    assert out.read_bytes() == b"a user's file"
    with pytest.raises(ValueError, match="--keep must lie in 1..2"):
        export_exported_program(fpn_export["ckpt"], tmp_path / "k.pt2", ProgramOptions(window=T, height=H, width=W, keep=3))
    with pytest.raises(ValueError, match="this network needs at least"):
        export_exported_program(fpn_export["ckpt"], tmp_path / "s.pt2", ProgramOptions(window=T, height=4, width=W))
    assert not (tmp_path / "k.pt2").exists() and not (tmp_path / "s.pt2").exists()


def test_not_an_export_or_damaged(fpn_export: dict, tmp_path: Path) -> None:
    text = tmp_path / "notes.pt2"
    text.write_text("hello")
    with pytest.raises(ProgramFormatError, match=f"{text}: not a .pt2 archive"):
        load_exported_program(text)
    with pytest.raises(ProgramFormatError, match="no extra/meta.json inside"):
        load_exported_program(fpn_export["ckpt"])  # a training checkpoint (a zip without our metadata)
    with pytest.raises(FileNotFoundError, match="exported program not found"):
        load_exported_program(tmp_path / "missing.pt2")

    def rewritten(name: str, change) -> Path:
        path = tmp_path / name
        with zipfile.ZipFile(fpn_export["model"]) as src, zipfile.ZipFile(path, "w") as dst:
            for item in src.infolist():
                dst.writestr(item, change(item.filename, src.read(item)))
        return path

    def pickled(filename: str, data: bytes) -> bytes:
        if filename.endswith("model_weights_config.json"):
            config = json.loads(data)
            first = next(iter(config["config"]))
            config["config"][first]["use_pickle"] = True
            return json.dumps(config).encode()
        return data

    with pytest.raises(ProgramFormatError, match="as a pickled object; refused"):
        load_exported_program(rewritten("pickled.pt2", pickled))

    def future(filename: str, data: bytes) -> bytes:
        return json.dumps({**json.loads(data), "format_version": 99}).encode() if filename.endswith("extra/meta.json") else data

    with pytest.raises(ProgramFormatError, match="version 99"):
        load_exported_program(rewritten("future.pt2", future))


def test_verification_catches_a_wrong_program(fpn_export: dict, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The check compares with eager for real: a dense stage that scales the features by 1.01 fails the export."""
    from segtrack.deploy import exported_program as module

    original = module.DenseStage.forward

    def scaled(self, frames, *state):
        padded, levels, objectness, deltas, new_state = original(self, frames, *state)
        return padded, [f * 1.01 for f in levels], objectness, deltas, new_state

    monkeypatch.setattr(module.DenseStage, "forward", scaled)
    with pytest.raises(ExportedProgramError, match="differs from the eager network by|eager network found"):
        export_exported_program(fpn_export["ckpt"], tmp_path / "bad.pt2", ProgramOptions(window=T, height=H, width=W))
    assert not (tmp_path / "bad.pt2").exists()


@pytest.mark.parametrize(
    "extra, message",
    [
        ([], "needs --height and --width"),
        (["--height", "64", "--width", "96", "--half"], "writes float32 for the CPU"),
        (["--height", "64", "--width", "96", "--with-tracker"], "cannot be combined with --format exported-program"),
    ],
    ids=["no-size", "half", "with-tracker"],
)
def test_cli_refuses_what_the_program_cannot_be(fpn_export: dict, tmp_path: Path, capsys: pytest.CaptureFixture,
                                                 extra: list, message: str) -> None:
    out = tmp_path / "x.pt2"
    rc = main(["export", "--checkpoint", str(fpn_export["ckpt"]), "--out", str(out), "--format", "exported-program", *extra])
    assert rc == 2 and message in capsys.readouterr().err and not out.exists()


def test_cli_keep_is_only_for_the_program(fpn_export: dict, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rc = main(["export", "--checkpoint", str(fpn_export["ckpt"]), "--out", str(tmp_path / "x.pt"), "--keep", "1"])
    assert rc == 2 and "--keep is for --format exported-program" in capsys.readouterr().err
