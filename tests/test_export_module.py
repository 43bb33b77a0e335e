"""TorchScript export: exported == eager (in a fresh process without segtrack), streaming, bad
input, metadata, fixed size, float16, the ``segtrack export`` command."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest
import torch

from segtrack.cli import main
from segtrack.deploy import ExportFormatError, ExportOptions, export_checkpoint, load_exported, read_metadata
from segtrack.deploy.load import quiet_jit_deprecation
from segtrack.inference import plan_windows
from segtrack.tracking import TrackerConfig

REPO = Path(__file__).resolve().parents[1]
T, H, W = 4, 48, 72  # export window, frame size
NUM_FRAMES = 10  # streamed sequence: windows [0,4) [2,6) [4,8) [6,10) with keep 2 (bilstm)
TOL = 1e-4

LOW_TRACKER = {
    "classes": {
        "car": {"score_threshold": 0.0, "min_mask_area": 5, "max_embedding_distance": 1e3, "keep_alive": 4},
        "pedestrian": {"score_threshold": 0.0, "min_mask_area": 5, "max_embedding_distance": 1e3, "keep_alive": 4},
    }
}


def tiny_config(**changes):
    from segtrack.models import TINY

    return TINY.replace(
        base_width=8, temporal_hidden=8, mask_head_channels=8, detections_per_img=6,
        rpn_pre_nms_top_n_test=40, rpn_post_nms_top_n_test=12, **changes,
    )


def save_checkpoint(path: Path, cfg, tracker: dict | None = LOW_TRACKER) -> Path:
    """A checkpoint in the segtrack format (what SegTrackModule writes, read by load_network)."""
    from segtrack.models import build_model
    from segtrack.training.checkpoint import MODEL_CONFIG_KEY, NET_PREFIX, TRACKER_CONFIG_KEY

    torch.manual_seed(0)
    net = build_model(cfg)
    # a trained recurrent module mixes frames and carries state; built, it is the identity
    # (zero output conv), which would leave the streaming-state checks nothing to see
    for name in ("merge", "proj"):
        if hasattr(net.temporal, name):
            torch.nn.init.normal_(getattr(net.temporal, name).weight, std=0.1)
    hparams = {MODEL_CONFIG_KEY: cfg.to_dict(), "lr": 1e-4}
    if tracker is not None:
        hparams[TRACKER_CONFIG_KEY] = TrackerConfig.from_dict(tracker).to_dict()
    torch.save({"state_dict": {NET_PREFIX + k: v for k, v in net.state_dict().items()},
                "hyper_parameters": hparams, "epoch": 2, "global_step": 17}, path)
    return path


def eager_network(ckpt: Path):
    from segtrack.training.checkpoint import load_network

    net, cfg, _ = load_network(ckpt)
    return net, cfg


def frames_uint8(n: int = NUM_FRAMES) -> torch.Tensor:
    """A square moving right over a textured background: [n, 3, H, W] uint8."""
    g = torch.Generator().manual_seed(3)
    frames = torch.randint(0, 120, (n, 3, H, W), dtype=torch.uint8, generator=g)
    for i in range(n):
        frames[i, :, 14:34, 6 + 3 * i : 26 + 3 * i] = 230
    return frames


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict:
    folder = tmp_path_factory.mktemp("export")
    ckpt = save_checkpoint(folder / "tiny.ckpt", tiny_config())
    report = export_checkpoint(ckpt, folder / "model.pt", ExportOptions(window=T))
    return {"ckpt": ckpt, "model": folder / "model.pt", "report": report}


@pytest.fixture(scope="module")
def loaded(exported: dict):
    """The exported module, loaded once (TorchScript optimises each new input shape on its first calls)."""
    return load_exported(exported["model"])[0]


def max_diff(eager: list[dict], scripted: list[dict]) -> float:
    assert len(eager) == len(scripted)
    worst = 0.0
    for a, b in zip(eager, scripted):
        assert sorted(a) == sorted(b) == ["boxes", "embeddings", "labels", "masks", "scores"]
        assert a["boxes"].shape[0] == b["boxes"].shape[0]  # same number of detections
        assert torch.equal(a["labels"], b["labels"])
        for key in ("boxes", "scores", "masks", "embeddings"):
            assert a[key].shape == b[key].shape and b[key].dtype == torch.float32, key
            if a[key].numel():
                worst = max(worst, (a[key].double() - b[key].double()).abs().max().item())
    return worst


# The child imports torch and torchvision only (torchvision registers nms/roi_align), never segtrack.
CHILD = textwrap.dedent(
    """
    import json, sys
    import torch, torchvision
    model_path, frames_path, plan_json, out_path = sys.argv[1:5]
    extra = {"meta.json": ""}
    module = torch.jit.load(model_path, _extra_files=extra)
    meta = json.loads(extra["meta.json"])
    frames = torch.load(frames_path)
    state, outputs = [], []
    with torch.inference_mode():
        for start, stop, keep in json.loads(plan_json):
            detections, state = module(frames[start:stop], state, keep)
            outputs.append(detections)
    torch.save({"outputs": outputs, "state": state, "window": meta["window"]}, out_path)
    print(json.dumps(sorted(m for m in sys.modules if m == "segtrack" or m.startswith("segtrack."))))
    """
)


def test_fresh_process_streams_like_eager(exported: dict, tmp_path: Path) -> None:
    frames = frames_uint8()
    torch.save(frames, tmp_path / "frames.pt")
    plans = [(p.start, p.stop, p.keep) for p in plan_windows(NUM_FRAMES, T, T // 2)]
    assert plans == [(0, 4, 2), (2, 6, 2), (4, 8, 2), (6, 10, 2), (8, 10, 2)]
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, str(exported["model"]), str(tmp_path / "frames.pt"), json.dumps(plans),
         str(tmp_path / "out.pt")],
        env={**os.environ, "OMP_NUM_THREADS": "1"},  # one thread, as conftest sets for the suite
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == []  # no segtrack module in the child
    child = torch.load(tmp_path / "out.pt")
    assert child["window"] == T

    net, _ = eager_network(exported["ckpt"])
    state: list[torch.Tensor] = []
    total = 0
    with torch.inference_mode():
        for (start, stop, keep), scripted in zip(plans, child["outputs"]):
            eager, state = net.stream(frames[start:stop].float().div(255.0), state, keep)
            assert max_diff(eager, scripted) <= TOL
            total += sum(int(d["boxes"].shape[0]) for d in eager)
    assert total > 0
    assert len(state) == len(child["state"]) == 2  # bilstm: (h, c) of the forward direction
    for a, b in zip(state, child["state"]):
        assert (a - b).abs().max().item() <= TOL


def test_float_input_equals_uint8_input(loaded) -> None:
    module = loaded
    frames = frames_uint8(T)
    with torch.inference_mode():
        from_uint8, state_u = module(frames, [], 2)
        from_float, state_f = module.stream(frames.float() / 255.0, [], 2)
    assert max_diff(from_uint8, from_float) == 0.0
    assert all(torch.equal(a, b) for a, b in zip(state_u, state_f))
    # a state carried to the next window changes its output (the state is really used)
    with torch.inference_mode():
        fresh, _ = module(frames[2:], [], 2)
        carried, _ = module(frames[2:], state_u, 2)
    assert any(not torch.equal(a["scores"], b["scores"]) for a, b in zip(fresh, carried))


@pytest.mark.parametrize(
    "make_input, state, keep, message",
    [
        (lambda f: f[0], [], 1, r"frames must be one window \[T, 3, H, W\]; got a 3-d tensor"),
        (lambda f: f[:, :2], [], 1, "frames must have 3 \\(RGB\\) channels"),
        (lambda f: f.long(), [], 1, "frames must be uint8 \\(0..255\\) or floating point \\(0..1\\); got int64"),
        (lambda f: f.float(), [], 1, "float frames must lie in \\[0, 1\\]"),
        (lambda f: torch.cat([f, f[:1]]), [], 1, f"a window holds 1..{T} frames .*got T = {T + 1}"),
        (lambda f: f, [], T + 1, f"keep must lie in 0..T = 0..{T}.*got {T + 1}"),
        (lambda f: f, [], -1, "keep must lie in 0..T"),
        (lambda f: f, [torch.zeros(1, 8, 3, 5)], 1, "state must be \\[\\] \\(first window\\) or the 2 tensors"),
        (lambda f: f, [torch.zeros(1, 8, 3, 5, dtype=torch.float64)] * 2, 1, "state\\[0\\] is not a state this model returned"),
    ],
    ids=["rank", "channels", "dtype", "float-range", "window-too-long", "keep-high", "keep-negative", "state-count", "state-dtype"],
)
def test_bad_input_gives_clear_error(loaded, make_input, state, keep, message: str) -> None:
    with pytest.raises(torch.jit.Error, match="segtrack exported model: " + message):
        loaded(make_input(frames_uint8(T)), state, keep)


def test_metadata_inside_the_file(exported: dict) -> None:
    meta = read_metadata(exported["model"])
    assert meta == exported["report"]["metadata"]
    _, loaded_meta = load_exported(exported["model"])
    assert loaded_meta == meta
    assert meta["format"] == "segtrack-torchscript" and meta["format_version"] == 1
    assert meta["class_names"] == ["background", "car", "pedestrian"]
    assert (meta["window"], meta["max_window"], meta["keep"], meta["offset"]) == (T, T, 2, 0)
    assert meta["input_size"] is None and meta["dtype"] == "float32" and meta["num_state"] == 2
    assert meta["input"]["normalisation"]["mean"] == pytest.approx([0.485, 0.456, 0.406])
    assert meta["input"]["channels"] == "RGB" and meta["input"]["dtypes"] == ["uint8", "float"]
    assert meta["tracker"] == TrackerConfig.from_dict(LOW_TRACKER).to_dict()  # the checkpoint's tracker
    assert meta["model_config"] == tiny_config().to_dict()
    assert meta["training"]["epoch"] == 2 and meta["training"]["global_step"] == 17
    assert meta["training"]["hyper_parameters"] == {"lr": 1e-4}
    from segtrack import __version__

    assert meta["segtrack_version"] == __version__
    check = exported["report"]["verify"]
    assert check["ran"] and check["detections"] > 0 and check["max_abs_diff"] <= 1e-4


def test_tracker_defaults_without_checkpoint_tracker(tmp_path: Path) -> None:
    ckpt = save_checkpoint(tmp_path / "plain.ckpt", tiny_config(temporal="none"), tracker=None)
    report = export_checkpoint(ckpt, tmp_path / "m.pt", ExportOptions(window=3, verify=False))
    meta = read_metadata(tmp_path / "m.pt")
    assert report["verify"] is None
    assert meta["tracker"] == TrackerConfig().to_dict()
    assert meta["tracker"]["classes"]["car"]["score_threshold"] == 0.85  # Track R-CNN's value
    assert (meta["keep"], meta["num_state"]) == (3, 0)


def test_half_export_builds_and_loads(exported: dict, tmp_path: Path) -> None:
    report = export_checkpoint(exported["ckpt"], tmp_path / "half.pt", ExportOptions(window=T, half=True))
    assert report["verify"]["ran"] is False  # CPU: torchvision's nms has no float16 kernel
    module, meta = load_exported(tmp_path / "half.pt")
    assert meta["dtype"] == "float16"
    dtypes = {p.dtype for p in module.parameters()}
    assert dtypes == {torch.float16}
    def stored_tensor_bytes(path: Path) -> int:
        with zipfile.ZipFile(path) as archive:
            return sum(i.file_size for i in archive.infolist() if "/data/" in i.filename)

    half_bytes, full_bytes = stored_tensor_bytes(tmp_path / "half.pt"), stored_tensor_bytes(exported["model"])
    assert 0.45 * full_bytes < half_bytes < 0.55 * full_bytes  # the weights are stored as float16


def test_not_an_export(tmp_path: Path, exported: dict) -> None:
    text = tmp_path / "notes.pt"
    text.write_text("hello")
    with pytest.raises(ExportFormatError, match=f"{text}: not a TorchScript file"):
        read_metadata(text)
    with pytest.raises(ExportFormatError, match=f"{text}: not a loadable TorchScript file"):
        load_exported(text)
    plain = tmp_path / "plain.pt"
    with quiet_jit_deprecation():
        torch.jit.save(torch.jit.script(torch.nn.Linear(2, 2)), str(plain))
    for reader in (read_metadata, load_exported):
        with pytest.raises(ExportFormatError, match="not one written by `segtrack export`"):
            reader(plain)
    # a newer format version is refused with a clear message
    bad = tmp_path / "future.pt"
    with zipfile.ZipFile(exported["model"]) as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename.endswith("/extra/meta.json"):
                data = json.dumps({**json.loads(data), "format_version": 99}).encode()
            dst.writestr(item, data)
    with pytest.raises(ExportFormatError, match="format_version 99"):
        read_metadata(bad)
    with pytest.raises(FileNotFoundError, match="exported model not found"):
        read_metadata(tmp_path / "missing.pt")


def test_cli_export_with_fixed_size(exported: dict, loaded, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "cli.pt"
    rc = main(["export", "--checkpoint", str(exported["ckpt"]), "--out", str(out), "--window", "3",
               "--height", str(H), "--width", str(W)])
    assert rc == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    assert f"window 3 (keep 1), input {H}x{W}, float32; verified" in printed
    module, meta = load_exported(out)
    assert (meta["window"], meta["input_size"]) == (3, [H, W])
    frames = frames_uint8(2)
    with torch.inference_mode():
        assert max_diff(loaded(frames, [], 2)[0], module(frames, [], 2)[0]) == 0.0
    with pytest.raises(torch.jit.Error, match=f"this export takes {H}x{W} \\(HxW\\) frames; got {H}x{W - 8}"):
        module(frames[..., : W - 8], [], 1)

    rc = main(["export", "--checkpoint", str(exported["ckpt"]), "--out", str(out)])
    assert rc == 2 and "exists; pass --overwrite" in capsys.readouterr().err
    rc = main(["export", "--checkpoint", str(exported["ckpt"]), "--out", str(tmp_path / "x.pt"), "--height", "40"])
    assert rc == 2 and "--height and --width must be given together" in capsys.readouterr().err
    missing = tmp_path / "none.ckpt"
    rc = main(["export", "--checkpoint", str(missing), "--out", str(tmp_path / "y.pt")])
    err = capsys.readouterr().err
    assert rc == 2 and "checkpoint file not found" in err and str(missing) in err
    assert not (tmp_path / "x.pt").exists() and not (tmp_path / "y.pt").exists()
