"""Damaged weights never load: zip CRCs and finite weights checked for checkpoints and exports;
an exported-model loader given a training checkpoint says how to export it."""

from __future__ import annotations

import re
import shutil
import struct
import zipfile
from pathlib import Path

import pytest
import torch

from segtrack.cli import main
from segtrack.deploy import ExportFormatError, ExportOptions, export_checkpoint, export_network, load_exported
from segtrack.deploy.run_exported import main as runner_main
from segtrack.training.checkpoint import load_network
from segtrack.utils.integrity import IntegrityError, check_finite

from test_export_module import save_checkpoint, tiny_config

DAMAGE = 4096  # bytes overwritten inside one tensor's member


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict:
    folder = tmp_path_factory.mktemp("integrity")
    ckpt = save_checkpoint(folder / "last.ckpt", tiny_config())
    model = folder / "model.pt"
    export_checkpoint(ckpt, model, ExportOptions(window=4, verify=False))
    return {"ckpt": ckpt, "model": model}


def largest_tensor_member(path: Path) -> zipfile.ZipInfo:
    with zipfile.ZipFile(path) as archive:
        return max((i for i in archive.infolist() if "/data/" in i.filename), key=lambda i: i.file_size)


def damage(src: Path, dst: Path) -> str:
    """Copy ``src`` to ``dst`` and zero 4 KiB in the middle of its largest tensor (finite values:
    only the CRC can tell). Returns the member's name."""
    shutil.copy(src, dst)
    info = largest_tensor_member(dst)
    assert info.compress_type == zipfile.ZIP_STORED and info.file_size >= 2 * DAMAGE
    with open(dst, "r+b") as handle:
        handle.seek(info.header_offset)
        header = handle.read(30)
        name_len, extra_len = struct.unpack("<HH", header[26:30])
        start = info.header_offset + 30 + name_len + extra_len + (info.file_size - DAMAGE) // 2
        handle.seek(start)
        before = handle.read(DAMAGE)
        assert before != bytes(DAMAGE)  # random weights: the zeros do change the member
        handle.seek(start)
        handle.write(bytes(DAMAGE))
    return info.filename


def test_intact_files_load(files: dict) -> None:
    net, _, _ = load_network(files["ckpt"])
    module, meta = load_exported(files["model"])
    assert meta["window"] == 4 and sum(p.numel() for p in net.parameters()) > 0


def test_damaged_checkpoint_names_file_and_member(files: dict, tmp_path: Path) -> None:
    bad = tmp_path / "bad.ckpt"
    member = damage(files["ckpt"], bad)
    # Without the check torch reads it: the damage is silent.
    weights = torch.load(bad, weights_only=True)["state_dict"]
    assert all(bool(torch.isfinite(v).all()) for v in weights.values() if v.is_floating_point())
    with pytest.raises(ValueError) as info:
        load_network(bad)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{bad}: damaged: member {member} fails its CRC-32 check")


def test_damaged_checkpoint_cli_one_line(files: dict, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    bad = tmp_path / "bad.ckpt"
    member = damage(files["ckpt"], bad)
    rc = main(["export", "--checkpoint", str(bad), "--out", str(tmp_path / "m.pt")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and member in err and str(bad) in err
    assert not (tmp_path / "m.pt").exists()


def test_damaged_export_names_file_and_member(files: dict, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    bad = tmp_path / "bad.pt"
    member = damage(files["model"], bad)
    with pytest.raises(ExportFormatError) as info:
        load_exported(bad)
    assert str(info.value).startswith(f"{bad}: damaged: member {member} fails its CRC-32 check")
    rc = runner_main(["--model", str(bad), "--source", str(tmp_path), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and member in err
    assert not (tmp_path / "out").exists()


def test_nan_weight_in_checkpoint_names_the_key(files: dict, tmp_path: Path) -> None:
    ckpt = torch.load(files["ckpt"], weights_only=True)
    key = next(k for k, v in ckpt["state_dict"].items() if v.is_floating_point() and v.numel() > 10)
    ckpt["state_dict"][key] = torch.full_like(ckpt["state_dict"][key], float("nan"))
    torch.save(ckpt, tmp_path / "nan.ckpt")  # a valid zip: the CRCs match
    with pytest.raises(ValueError) as info:
        load_network(tmp_path / "nan.ckpt")
    n = ckpt["state_dict"][key].numel()
    assert str(info.value).startswith(f"{tmp_path / 'nan.ckpt'}: tensor {key} holds {n} non-finite value(s) (NaN or inf) of {n}")


def test_inf_weight_in_export_names_the_key(files: dict, tmp_path: Path) -> None:
    net, cfg, _ = load_network(files["ckpt"])
    name, param = next((n, p) for n, p in net.named_parameters() if p.numel() > 10)
    with torch.no_grad():
        param.view(-1)[3] = float("inf")
    export_network(net, cfg, tmp_path / "inf.pt", ExportOptions(window=4, verify=False))
    with pytest.raises(ExportFormatError) as info:
        load_exported(tmp_path / "inf.pt")
    # The scripted wrapper holds the network as its `net` attribute.
    assert str(info.value).startswith(f"{tmp_path / 'inf.pt'}: tensor net.{name} holds 1 non-finite value(s)")


def test_finite_check_is_exact_when_the_sum_overflows() -> None:
    big = torch.full((4,), 3e38)  # finite values whose float32 sum is inf
    check_finite([("big", big), ("ints", torch.arange(3))], "x")
    with pytest.raises(IntegrityError, match="x: tensor bad holds 1 non-finite"):
        check_finite([("big", big), ("bad", torch.tensor([1.0, float("-inf")]))], "x")


def test_runner_given_a_checkpoint_says_how_to_export(files: dict, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rc = runner_main(["--model", str(files["ckpt"]), "--source", str(tmp_path), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert "is a training checkpoint" in err and f"segtrack export --checkpoint {files['ckpt']}" in err
    assert "corrupt" not in err


def test_resuming_from_a_damaged_checkpoint_names_the_member(tmp_path: Path) -> None:
    # Lightning's own loader (train.py --ckpt_path) goes through AtomicCheckpointIO.load_checkpoint.
    from segtrack.training.checkpoint import AtomicCheckpointIO

    io = AtomicCheckpointIO()
    good = tmp_path / "good.ckpt"
    io.save_checkpoint({"state_dict": {"net.w": torch.arange(4096, dtype=torch.float32)}, "epoch": 0}, good)
    assert torch.equal(io.load_checkpoint(good)["state_dict"]["net.w"], torch.arange(4096, dtype=torch.float32))
    damaged = tmp_path / "damaged.ckpt"
    data = bytearray(good.read_bytes())
    with zipfile.ZipFile(good) as archive:
        info = next(i for i in archive.infolist() if i.file_size >= 16384)
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    data[start + 100 : start + 200] = b"\x7f" * 100
    damaged.write_bytes(bytes(data))
    with pytest.raises(IntegrityError, match=rf"damaged.ckpt.*{re.escape(info.filename)}"):
        io.load_checkpoint(damaged)
    nan = tmp_path / "nan.ckpt"
    io.save_checkpoint({"state_dict": {"net.w": torch.full((3,), float("nan"))}}, nan)
    with pytest.raises(IntegrityError, match="net.w"):
        io.load_checkpoint(nan)
