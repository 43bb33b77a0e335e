"""Streaming inference end to end: fake and tiny real networks, CLI, outputs, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from segtrack.cli import main
from segtrack.data import read_mots_txt
from segtrack.data.png_format import read_instance_png
from segtrack.inference import OutputOptions, default_keep, inference_size, track_source
from segtrack.pipeline import LoadedNetwork, StreamOptions
from segtrack.tracking import TrackerConfig
from video_helpers import corrupt_mjpeg_frames

REPO = Path(__file__).resolve().parents[1]
H, W = 60, 90  # synthetic frames
SQ = 16  # side of the moving square


def square_mask(i: int) -> np.ndarray:
    """Ground truth of frame i: a SQ x SQ square moving 3 px right per frame."""
    m = np.zeros((H, W), bool)
    y, x = 20, 5 + 3 * i
    m[y : y + SQ, x : x + SQ] = True
    return m


def square_frame_bgr(i: int) -> np.ndarray:
    img = np.full((H, W, 3), 40, np.uint8)
    img[square_mask(i)] = 230
    return img


def write_square_video(path: Path, n: int, fourcc: str = "MJPG") -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 10.0, (W, H))
    assert writer.isOpened()
    for i in range(n):
        writer.write(square_frame_bgr(i))
    writer.release()
    return path


def write_square_folder(folder: Path, frames: range) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for i in frames:
        assert cv2.imwrite(str(folder / f"{i:06d}.png"), square_frame_bgr(i))
    return folder



class FakeConfig:
    """The ModelConfig fields inference reads."""

    def __init__(self, min_size=None, max_size=None, temporal="bilstm", embedding_dim=8):
        self.min_size, self.max_size = min_size, max_size
        self.temporal, self.temporal_layers, self.embedding_dim = temporal, 2, embedding_dim


class BrightBlobNet(torch.nn.Module):
    """Implements the ``stream`` contract: one car per frame, the pixels brighter than 0.5.

    The state is a single counter of frames consumed, so the test can check what each window
    receives. Every call is recorded.
    """

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[tuple[tuple[int, ...], float, int]] = []

    def stream(self, images: torch.Tensor, state: list[torch.Tensor], keep: int):
        seen = float(state[0]) if state else 0.0
        self.calls.append((tuple(images.shape), seen, keep))
        dets = []
        for img in images:
            mask = img[0] > 0.5
            ys, xs = torch.nonzero(mask, as_tuple=True)
            box = torch.stack([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]).float()[None]
            dets.append(
                {
                    "boxes": box,
                    "labels": torch.tensor([1]),
                    "scores": torch.tensor([0.99]),
                    "masks": img[0][None, None].clamp(0, 1),  # brightness as the "probability"
                    "embeddings": torch.zeros(1, 8),
                }
            )
        return dets, [torch.tensor(seen + keep)]


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum()) / float((a | b).sum())


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """Tiny convolutions on a shared 2-core machine run many times faster on one thread."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


LOW_TRACKER = {
    "classes": {
        "car": {"score_threshold": 0.0, "min_mask_area": 5, "max_embedding_distance": 1e3, "keep_alive": 4},
        "pedestrian": {"score_threshold": 0.0, "min_mask_area": 5, "max_embedding_distance": 1e3, "keep_alive": 4},
    }
}


def test_input_size_and_window_defaults() -> None:
    assert inference_size(FakeConfig(), 375, 1242) == (375, 1242)
    assert inference_size(FakeConfig(min_size=48, max_size=96), 432, 768) == (48, 85)
    assert inference_size(FakeConfig(min_size=200, max_size=300), 375, 1242) == (91, 300)
    assert default_keep(FakeConfig(temporal="bilstm"), 8) == (4, 0)
    assert default_keep(FakeConfig(temporal="conv3d"), 8) == (4, 2)  # 2 layers: +-2 frames of context
    assert default_keep(FakeConfig(temporal="lstm"), 8) == (8, 0)
    assert default_keep(FakeConfig(temporal="none"), 8) == (8, 0)


def test_fake_network_on_image_folder(tmp_path: Path) -> None:
    seq = write_square_folder(tmp_path / "image_02" / "0003", range(2, 22))  # KITTI numbering from 2
    net = BrightBlobNet()
    out = tmp_path / "out"
    summary = track_source(
        LoadedNetwork(net, FakeConfig(min_size=30, max_size=60)), seq, OutputOptions(out, png=True, trajectories=True),
        StreamOptions(window=4, keep=2), LOW_TRACKER, progress=False,
    )
    # windows of 4 frames at half resolution, each receiving the state after `keep` frames
    assert [c[0] for c in net.calls[:-1]] == [(4, 3, 30, 45)] * 9
    assert [c[1] for c in net.calls] == [2.0 * i for i in range(len(net.calls))]
    seqres = read_mots_txt(out / "0003.txt", validate=True)
    assert sorted(seqres.frames) == list(range(2, 22))
    for f, objs in seqres.frames.items():
        assert [(o.obj_id, o.class_id, o.height, o.width) for o in objs] == [(1, 1, H, W)]
        assert iou(objs[0].decode().astype(bool), square_mask(f)) > 0.8  # mapped back from 30x45
    png = read_instance_png(out / "instances" / "0003" / "000007.png", frame=7)
    assert [(o.obj_id, o.class_id) for o in png] == [(1001, 1)]
    cap = cv2.VideoCapture(str(out / "0003_overlay.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 20 and int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)) == W
    cap.release()
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk == json.loads(json.dumps(summary))
    assert summary["frames"] == 20 and summary["tracks"] == {"car": 1, "pedestrian": 0}
    s = summary["sequences"]["0003"]
    assert s["size"] == [H, W] and s["input_size"] == [30, 45] and s["objects"] == 20 and s["skipped_frames"] == []
    assert (summary["window"], summary["keep"], summary["offset"]) == (4, 2, 0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["image_02", "out"]  # no temporary leftovers


def test_corrupt_frame_in_video_is_skipped_and_indices_kept(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    video = write_square_video(tmp_path / "clip.avi", 12)
    corrupt_mjpeg_frames(video, [5])
    summary = track_source(
        LoadedNetwork(BrightBlobNet(), FakeConfig()), video, OutputOptions(tmp_path / "out"), StreamOptions(window=3, keep=3),
        LOW_TRACKER, progress=False,
    )
    err = capsys.readouterr().err
    assert "frame 5 skipped" in err and "clip.avi" in err
    seq = read_mots_txt(tmp_path / "out" / "clip.txt", validate=True)
    assert sorted(seq.frames) == [0, 1, 2, 3, 4, 6, 7, 8, 9, 10, 11]
    # frame 6 is the real frame 6 (the square has moved on), not frame 5 renumbered
    assert iou(seq.frames[6][0].decode().astype(bool), square_mask(6)) > 0.8
    assert summary["frames"] == 11
    assert summary["sequences"]["clip"]["skipped_frames"][0]["index"] == 5
    cap = cv2.VideoCapture(str(tmp_path / "out" / "clip_overlay.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 11
    cap.release()


def test_dataset_root_with_seqmap(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    write_square_folder(root / "image_02" / "0000", range(0, 8))
    write_square_folder(root / "image_02" / "0001", range(0, 6))
    seqmap = tmp_path / "val.seqmap"
    seqmap.write_text("0000 empty 000002 000006\n0001 empty 000000 000005\n")
    summary = track_source(
        LoadedNetwork(BrightBlobNet(), FakeConfig(temporal="none")), root, OutputOptions(tmp_path / "out", video=False),
        StreamOptions(window=4), LOW_TRACKER, seqmap=seqmap, progress=False,
    )
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        ".segtrack-output", "0000.txt", "0001.txt", "run.seqmap", "summary.json"
    ]
    # The seqmap of the frames the run covered, for `segtrack eval --frames seqmap`.
    assert (tmp_path / "out" / "run.seqmap").read_text() == "0000 empty 000002 000006\n0001 empty 000000 000005\n"
    assert summary["seqmap"] == "run.seqmap"
    assert sorted(read_mots_txt(tmp_path / "out" / "0000.txt").frames) == [2, 3, 4, 5, 6]
    assert sorted(read_mots_txt(tmp_path / "out" / "0001.txt").frames) == list(range(6))
    assert summary["frames"] == 11 and summary["tracks"]["car"] == 2 and summary["keep"] == 4


def test_existing_output_refused_unless_overwrite(tmp_path: Path) -> None:
    seq = write_square_folder(tmp_path / "seq", range(3))
    out = tmp_path / "out"
    net = LoadedNetwork(BrightBlobNet(), FakeConfig())
    kwargs = dict(tracker_config=LOW_TRACKER, progress=False)
    track_source(net, seq, OutputOptions(out, video=False), **kwargs)
    (out / "keep.txt").write_text("old")
    with pytest.raises(FileExistsError, match="--overwrite"):
        track_source(net, seq, OutputOptions(out, video=False), **kwargs)
    assert (out / "keep.txt").read_text() == "old"
    track_source(net, seq, OutputOptions(out, video=False, overwrite=True), **kwargs)
    assert sorted(p.name for p in out.iterdir()) == [".segtrack-output", "run.seqmap", "seq.txt", "summary.json"]


def test_overwrite_never_replaces_the_source_or_a_users_folder(tmp_path: Path) -> None:
    # Regression: `--out d --overwrite` with `--source d/frames` deleted the frames (exit 0).
    frames = write_square_folder(tmp_path / "d" / "frames", range(3))
    (tmp_path / "d" / "notes.txt").write_text("mine")
    before = sorted(p.name for p in frames.iterdir())
    net = LoadedNetwork(BrightBlobNet(), FakeConfig())
    kwargs = dict(tracker_config=LOW_TRACKER, progress=False)
    for out, relation in ((tmp_path / "d", "contains"), (frames, "is"), (frames / "out", "lies inside")):
        with pytest.raises(ValueError, match=f"{relation} the input"):
            track_source(net, frames, OutputOptions(out, video=False, overwrite=True), **kwargs)
    users = tmp_path / "users_folder"
    users.mkdir()
    (users / "thesis.tex").write_text("x")
    with pytest.raises(ValueError, match="segtrack did not write"):
        track_source(net, frames, OutputOptions(users, video=False, overwrite=True), **kwargs)
    (tmp_path / "plain.txt").write_text("x")
    with pytest.raises(ValueError, match="is a file"):
        track_source(net, frames, OutputOptions(tmp_path / "plain.txt", video=False, overwrite=True), **kwargs)
    assert sorted(p.name for p in frames.iterdir()) == before
    assert (tmp_path / "d" / "notes.txt").read_text() == "mine" and (users / "thesis.tex").read_text() == "x"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d", "plain.txt", "users_folder"]


def test_failure_mid_run_leaves_nothing(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    write_square_folder(root / "image_02" / "0000", range(4))
    (root / "image_02" / "0001").mkdir(parents=True)
    (root / "image_02" / "0001" / "000000.png").write_bytes(b"broken")  # no readable frame at all
    with pytest.raises(ValueError, match="no readable frames"):
        track_source(LoadedNetwork(BrightBlobNet(), FakeConfig()), root, OutputOptions(tmp_path / "out"), tracker_config=LOW_TRACKER,
                     progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_half_needs_cuda(tmp_path: Path) -> None:
    seq = write_square_folder(tmp_path / "seq", range(2))
    with pytest.raises(ValueError, match="--half needs a CUDA device"):
        track_source(LoadedNetwork(BrightBlobNet(), FakeConfig()), seq, OutputOptions(tmp_path / "out"), StreamOptions(half=True),
                     progress=False)


# ---------------------------------------------------------------- a real (tiny, untrained) network


def tiny_config():
    from segtrack.models import TINY

    # Few proposals and thin layers: ~15 ms per 48x80 frame on one CPU core.
    return TINY.replace(
        min_size=48, max_size=96, base_width=8, temporal_hidden=8, mask_head_channels=8,
        detections_per_img=5, rpn_pre_nms_top_n_test=30, rpn_post_nms_top_n_test=10,
    )


def save_checkpoint(path: Path, cfg) -> Path:
    """A checkpoint in the segtrack format (what SegTrackModule writes, read by load_network)."""
    from segtrack.models import build_model
    from segtrack.training.checkpoint import MODEL_CONFIG_KEY, NET_PREFIX, TRACKER_CONFIG_KEY

    torch.manual_seed(0)
    net = build_model(cfg)
    torch.save(
        {
            "state_dict": {NET_PREFIX + k: v for k, v in net.state_dict().items()},
            "hyper_parameters": {MODEL_CONFIG_KEY: cfg.to_dict(), TRACKER_CONFIG_KEY: TrackerConfig.from_dict(LOW_TRACKER).to_dict()},
            "epoch": 3,
            "global_step": 42,
        },
        path,
    )
    return path


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return save_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny.ckpt", tiny_config())


def check_outputs(out: Path, seq: str, height: int, width: int, frames: int) -> dict:
    result = read_mots_txt(out / f"{seq}.txt", validate=True)
    assert all(o.height == height and o.width == width for o in result.objects())
    assert all(0 <= f < frames for f in result.frames)
    cap = cv2.VideoCapture(str(out / f"{seq}_overlay.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == frames
    assert (int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)), int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))) == (height, width)
    cap.release()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == frames
    assert summary["sequences"][seq]["objects"] == len(result)
    return summary


def test_cli_tiny_network_on_video(tmp_path: Path, tiny_checkpoint: Path, capsys: pytest.CaptureFixture) -> None:
    video = write_square_video(tmp_path / "clip.mp4", 10, fourcc="mp4v")
    out = tmp_path / "out"
    rc = main(["track", "--checkpoint", str(tiny_checkpoint), "--source", str(video), "--out", str(out), "--window", "4", "--png", "--trajectories"])
    assert rc == 0, capsys.readouterr().err
    summary = check_outputs(out, "clip", H, W, 10)
    assert summary["sequences"]["clip"]["input_size"] == [48, 72]  # min_size 48 on the 60x90 source
    assert summary["tracker"]["classes"]["car"]["score_threshold"] == 0.0  # the checkpoint's tracker
    assert summary["checkpoint"] == str(tiny_checkpoint) and (summary["window"], summary["keep"]) == (4, 2)
    assert len(list((out / "instances" / "clip").iterdir())) == 10
    assert "wrote" in capsys.readouterr().out


def test_infer_py_is_segtrack_track(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    import os
    import subprocess
    import sys

    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    run = lambda *a: subprocess.run([sys.executable, str(REPO / "infer.py"), *a], capture_output=True, text=True, timeout=300, env=env)  # noqa: E731
    helped = run("--help")
    assert helped.returncode == 0
    with pytest.raises(SystemExit):
        main(["track", "--help"])
    assert helped.stdout == capsys.readouterr().out  # the same parser, option for option
    missing = run("--checkpoint", "x.ckpt", "--source", str(tmp_path / "none.mp4"), "--out", str(tmp_path / "out"))
    assert missing.returncode == 2
    assert "segtrack track: error:" in missing.stderr and "none.mp4: source not found" in missing.stderr


@pytest.mark.parametrize(
    "make_source,message",
    [
        (lambda d: d / "missing.mp4", "source not found"),
        (lambda d: (d / "garbage.mp4").write_bytes(b"x" * 300) and d / "garbage.mp4", "cannot open this file as a video"),
        (lambda d: write_square_video(d / "empty.avi", 0), "zero frames"),
    ],
)
def test_cli_bad_sources(tmp_path: Path, tiny_checkpoint: Path, capsys: pytest.CaptureFixture, make_source, message: str) -> None:
    source = make_source(tmp_path)
    rc = main(["track", "--checkpoint", str(tiny_checkpoint), "--source", str(source), "--out", str(tmp_path / "out")])
    assert rc == 2
    err = capsys.readouterr().err
    assert message in err and str(source) in err
    assert not (tmp_path / "out").exists()


def test_cli_bad_checkpoints(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    seq = write_square_folder(tmp_path / "seq", range(2))
    other = tmp_path / "other.ckpt"
    torch.save({"model": {"w": torch.zeros(2)}}, other)
    text = tmp_path / "notes.ckpt"
    text.write_text("hello")
    for ckpt, message in [(other, "not a segtrack checkpoint"), (text, "not a segtrack checkpoint"), (tmp_path / "none.ckpt", "not found")]:
        rc = main(["track", "--checkpoint", str(ckpt), "--source", str(seq), "--out", str(tmp_path / "out")])
        err = capsys.readouterr().err
        assert rc == 2 and message in err and str(ckpt) in err
    assert not (tmp_path / "out").exists()


def test_cli_existing_output(tmp_path: Path, tiny_checkpoint: Path, capsys: pytest.CaptureFixture) -> None:
    seq = write_square_folder(tmp_path / "seq", range(2))
    args = ["track", "--checkpoint", str(tiny_checkpoint), "--source", str(seq), "--out", str(tmp_path / "out"), "--no-video", "--quiet"]
    assert main(args) == 0
    assert main(args) == 2
    assert "exists; pass --overwrite" in capsys.readouterr().err
    assert main([*args, "--overwrite"]) == 0
    assert (tmp_path / "out" / "seq.txt").is_file()
    # A folder segtrack did not write is refused even with --overwrite, with exit 2 and nothing lost.
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "a.png").write_bytes(b"x")
    assert main([*args[:6], str(tmp_path / "mine"), "--no-video", "--quiet", "--overwrite"]) == 2
    assert "segtrack did not write" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "mine").iterdir()) == ["a.png"]


def test_real_video_end_to_end(tmp_path: Path, tiny_checkpoint: Path, car_video: Path) -> None:
    out = tmp_path / "out"
    rc = main(["track", "--checkpoint", str(tiny_checkpoint), "--source", str(car_video), "--out", str(out), "--max-frames", "30", "--window", "6", "--quiet"])
    assert rc == 0
    summary = check_outputs(out, "car-detection", 432, 768, 30)
    assert summary["sequences"]["car-detection"]["input_size"] == [48, 85]
    assert summary["sequences"]["car-detection"]["frames_expected"] == 30


def test_cli_bad_options(tmp_path: Path, tiny_checkpoint: Path, capsys: pytest.CaptureFixture) -> None:
    seq = write_square_folder(tmp_path / "seq", range(2))
    base = ["track", "--checkpoint", str(tiny_checkpoint), "--source", str(seq), "--out", str(tmp_path / "out")]
    assert main([*base, "--window", "4", "--keep", "5"]) == 2
    assert "--keep 5 must be at most the window length 4 (--window)" in capsys.readouterr().err
    assert main([*base, "--device", "tpu"]) == 2
    assert "--device: expected cpu, cuda or cuda:N" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([*base, "--max-frames", "0"])
    assert "expected a positive integer" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_keep_longer_than_window_names_the_arguments(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # Regression: the error said "keep must be between 1 and the window length 8" without naming
    # --keep/--window. Checked before the checkpoint is read, and nothing is written.
    argv = ["track", "--checkpoint", str(tmp_path / "none.ckpt"), "--source", str(tmp_path), "--out", str(tmp_path / "out")]
    assert main(argv + ["--keep", "9"]) == 2
    assert "--keep 9 must be at most the window length 8 (--window)" in capsys.readouterr().err
    assert main(argv + ["--keep", "5", "--window", "4"]) == 2
    assert "--keep 5 must be at most the window length 4" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
