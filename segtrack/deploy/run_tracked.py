"""Run a network + tracker file (``segtrack export --with-tracker``) over a folder of frames.

    python -m segtrack.deploy.run_tracked --model tracked.pt --frames DIR --out SEQ.txt
        [--max-frames N] [--device cpu|cuda] [--threads N] [--overwrite]

Imports torch and torchvision only (torchvision registers the ``torchvision::nms`` /
``roi_align`` operators the scripted network calls, and decodes the PNG/JPEG frames); nothing of
segtrack is needed, so the file and this script are all a deployment carries. It writes the KITTI
MOTS txt ``segtrack track`` writes for the same frames (``frame track_id class_id H W rle`` per
object, COCO compressed RLE), byte for byte when the frames are at the network's input size (see
:mod:`segtrack.deploy.tracked_module` for the resize), and prints one line with frames and
frames/s. The C++ runner in ``deploy/cpp`` does the same from libtorch.

Frames: the folder's ``.png``/``.jpg``/``.jpeg`` files; with all names numeric (``000000.png``,
KITTI's layout) a file's number is its frame index, else the files are taken in natural order
(``frame2`` before ``frame10``) with indices 0, 1, ... (``segtrack track``'s rule).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any, Dict, Iterator, List, Sequence, Tuple

import torch
import torchvision  # noqa: F401  (registers the torchvision:: operators the scripted graph calls)
from torchvision.io import ImageReadMode, decode_image, read_file

META_FILE = "meta.json"
CONTENTS = "network+tracker"
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
# The exported file warns on every load that TorchScript is deprecated; its meta.json says so.
JIT_DEPRECATION = r".*torch\.jit\..* is deprecated"


class RunError(ValueError):
    """A bad argument, frame folder or model file (the message names it)."""


def load_tracked(path: str | os.PathLike, device: str = "cpu") -> Tuple[torch.jit.ScriptModule, Dict[str, Any]]:
    """``(module, metadata)`` of a network + tracker file; ``RunError`` if it is not one."""
    path = Path(path)
    if not path.is_file():
        raise RunError(f"{path}: model file not found")
    extra = {META_FILE: ""}
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=JIT_DEPRECATION, category=FutureWarning)
            module = torch.jit.load(str(path), map_location=device, _extra_files=extra)
    except RuntimeError as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise RunError(f"{path}: not a loadable TorchScript file ({first})") from err
    try:
        meta = json.loads(extra[META_FILE]) if extra[META_FILE] else None
    except json.JSONDecodeError as err:
        raise RunError(f"{path}: {META_FILE} is not valid JSON: {err}") from err
    if not isinstance(meta, dict) or meta.get("contents") != CONTENTS:
        raise RunError(
            f"{path}: not a network + tracker file (its {META_FILE} lacks contents {CONTENTS!r}); "
            "write one with `segtrack export --with-tracker`, or run a network-only file with "
            "python -m segtrack.deploy.run_exported"
        )
    module.eval()
    return module, meta


def frame_files(folder: str | os.PathLike) -> List[Tuple[int, Path]]:
    """``(frame index, file)`` of every image of ``folder``, in frame order (module docstring)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise RunError(f"{folder}: expected a folder of PNG/JPEG frames")
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES]
    if not files:
        raise RunError(f"{folder}: no .png/.jpg/.jpeg files")
    if all(p.stem.isdigit() for p in files):
        indexed = sorted((int(p.stem), p) for p in files)
        for (a, pa), (b, pb) in zip(indexed, indexed[1:]):
            if a == b:
                raise RunError(f"{folder}: two files give frame {a}: {pa.name} and {pb.name}")
        return indexed
    return list(enumerate(sorted(files, key=natural_key)))


def natural_key(path: Path) -> List[Any]:
    """Sort key: digit runs compare as numbers (``frame2`` < ``frame10``)."""
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", path.name)]


def read_frame(path: Path) -> torch.Tensor:
    """``uint8 [3, H, W]`` RGB of an image file; ``RunError`` naming it when it cannot be decoded."""
    try:
        image = decode_image(read_file(str(path)), mode=ImageReadMode.RGB)
    except RuntimeError as err:
        raise RunError(f"{path}: cannot decode the image ({str(err).strip().splitlines()[0]})") from err
    return image


def rle_string(mask: torch.Tensor) -> str:
    """COCO compressed RLE counts of ``bool [H, W]`` (pycocotools' string: column-major runs,
    starting with the background run; from the third on, each run as the difference to the run
    two before, in 5-bit groups with a continuation bit, offset by 48)."""
    flat = mask.t().reshape(-1).to(torch.int8)
    change = torch.nonzero(flat[1:] != flat[:-1]).flatten() + 1
    edges = [0, *change.tolist(), int(flat.numel())]
    runs = [b - a for a, b in zip(edges, edges[1:])]
    if flat.numel() and bool(flat[0]):
        runs.insert(0, 0)  # the first run counts background pixels
    chars = []
    for i, run in enumerate(runs):
        x = run - runs[i - 2] if i > 2 else run
        more = True
        while more:
            c = x & 0x1F
            x >>= 5
            more = x != -1 if c & 0x10 else x != 0
            if more:
                c |= 0x20
            chars.append(chr(c + 48))
    return "".join(chars)


def mots_lines(frame: int, result: Dict[str, torch.Tensor]) -> List[str]:
    """The KITTI MOTS txt lines of one emitted frame (``segtrack track``'s format)."""
    masks = result["masks"].cpu()
    ids = result["track_ids"].tolist()
    classes = result["classes"].tolist()
    h, w = int(masks.shape[1]), int(masks.shape[2])
    return [f"{frame} {i} {c} {h} {w} {rle_string(m)}" for i, c, m in zip(ids, classes, masks)]


def track_frames(
    module: torch.jit.ScriptModule, frames: Sequence[Tuple[int, Path]], device: str = "cpu"
) -> Iterator[Tuple[int, Dict[str, torch.Tensor]]]:
    """``(frame index, tracked objects)`` for every frame, in order: one frame pushed at a time.

    Runs without TorchScript's graph optimisation: the number of detections and tracks changes
    every frame, and the profiling executor re-specialises the graph for new shapes again and
    again (about 6x slower on the test clip; same results).
    """
    module.reset()
    with torch.inference_mode(), torch.jit.optimized_execution(False):
        for index, path in frames:
            image = read_frame(path).to(device)
            for result in module(image.unsqueeze(0)):
                yield frames[int(result["position"])][0], result
        for result in module.finish():
            yield frames[int(result["position"])][0], result


def run(model: str, folder: str, out: str, *, max_frames: int | None = None, device: str = "cpu",
        overwrite: bool = False) -> Dict[str, Any]:
    """Track ``folder`` with ``model`` and write ``out`` (atomically); returns frames, objects, fps."""
    out_path = Path(out)
    if out_path.exists() and not overwrite:
        raise RunError(f"{out_path} exists; pass --overwrite to replace it")
    if out_path.is_dir():
        raise RunError(f"--out {out_path} is a folder; expected a .txt file path")
    frames = frame_files(folder)
    if max_frames is not None:
        frames = frames[:max_frames]
    module, _meta = load_tracked(model, device)
    lines: List[str] = []
    started = time.perf_counter()
    count = 0
    for index, result in track_frames(module, frames, device):
        lines.extend(mots_lines(index, result))
        count += 1
    seconds = time.perf_counter() - started
    _write_atomic(out_path, "".join(line + "\n" for line in lines))
    return {"frames": count, "objects": len(lines), "seconds": seconds, "fps": count / seconds if seconds > 0 else 0.0}


def _write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m segtrack.deploy.run_tracked",
                                     description="Track a folder of frames with a network + tracker file.")
    parser.add_argument("--model", required=True, help="file written by `segtrack export --with-tracker`")
    parser.add_argument("--frames", required=True, metavar="DIR", help="folder of PNG/JPEG frames (RGB)")
    parser.add_argument("--out", required=True, metavar="SEQ_TXT", help="KITTI MOTS txt to write")
    parser.add_argument("--max-frames", type=int, default=None, metavar="N", help="read at most N frames")
    parser.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    parser.add_argument("--threads", type=int, default=None, metavar="N", help="torch CPU threads")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.max_frames is not None and args.max_frames < 1:
        print(f"run_tracked: error: --max-frames must be >= 1, got {args.max_frames}", file=sys.stderr)
        return 2
    if args.threads is not None:
        if args.threads < 1:
            print(f"run_tracked: error: --threads must be >= 1, got {args.threads}", file=sys.stderr)
            return 2
        torch.set_num_threads(args.threads)
    try:
        report = run(args.model, args.frames, args.out, max_frames=args.max_frames, device=args.device,
                     overwrite=args.overwrite)
    except (RunError, OSError) as err:
        print(f"run_tracked: error: {err}", file=sys.stderr)
        return 2
    except (RuntimeError, torch.jit.Error) as err:  # the module refused its input (frame sizes, device)
        print(f"run_tracked: error: {str(err).strip().splitlines()[-1]}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}: {report['frames']} frames, {report['objects']} objects, "
          f"{report['fps']:.2f} frames/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
