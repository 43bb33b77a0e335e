"""A contact sheet of a dataset's frames with masks tinted per id and ids/classes written on them.

Works on any dataset in the KITTI MOTS layout (built-in or real, when the frames exist), so a
person can look at what a model will be trained on.
"""

from __future__ import annotations

import math
import zlib
from pathlib import Path

import cv2
import numpy as np

from segtrack.data import CLASS_NAMES, IGNORE, DatasetLayoutError, read_mots_txt, read_seqmap
from segtrack.utils.atomic import atomic_write_bytes

SHEET_MAX_WIDTH = 1600  # px; tiles are arranged in as many columns as fit
TILE_MIN_WIDTH = 480  # px; small frames are enlarged (nearest) so the text stays legible


def id_colour(obj_id: int) -> tuple[int, int, int]:
    """A stable, saturated RGB colour for an object id (CRC32 of the id picks the hue).

    A well-mixing hash rather than ``id * golden ratio``: ids 1001 and 2001 (a car and a
    pedestrian) must not get near-identical hues.
    """
    hue = zlib.crc32(str(obj_id).encode("ascii")) % 180
    hsv = np.array([[[hue, 220, 255]]], np.uint8)
    r, g, b = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0]
    return int(r), int(g), int(b)


def _pick_sequence(root: Path, sequence: str | None) -> str:
    if sequence is not None:
        if not (root / "image_02" / sequence).is_dir():
            raise DatasetLayoutError(f"{root / 'image_02' / sequence}: no frames for sequence {sequence!r}")
        return sequence
    seqmap = root / "seqmaps" / "fulltrain.seqmap"
    if seqmap.is_file():
        return read_seqmap(seqmap)[0].name
    seqs = sorted(p.name for p in (root / "image_02").glob("*") if p.is_dir())
    if not seqs:
        raise DatasetLayoutError(f"{root / 'image_02'}: no sequence folders (expected image_02/<seq>/<frame:06d>.png)")
    return seqs[0]


def render_tile(rgb: np.ndarray, objects: list, label: str, upscale: int = 1) -> np.ndarray:
    """One annotated frame ``uint8 [H*up, W*up, 3]`` RGB: tinted masks, contours, id/class text."""
    img = rgb.astype(np.float32)
    for obj in objects:
        m = obj.decode().astype(bool)
        if obj.class_id == IGNORE:
            # Grey wash with diagonal hatching: visibly "not scored".
            hatch = ((np.add.outer(np.arange(m.shape[0]), np.arange(m.shape[1])) // 3) % 3 == 0) & m
            img[m] = 0.6 * img[m] + 0.4 * 128
            img[hatch] = 0.5 * img[hatch] + 0.5 * 230
        else:
            img[m] = 0.5 * img[m] + 0.5 * np.array(id_colour(obj.obj_id), np.float32)
    out = np.clip(img, 0, 255).astype(np.uint8)
    if upscale > 1:
        out = cv2.resize(out, None, fx=upscale, fy=upscale, interpolation=cv2.INTER_NEAREST)
    out = np.ascontiguousarray(out)
    for obj in objects:
        if obj.class_id == IGNORE:
            continue
        m = obj.decode()
        if upscale > 1:
            m = cv2.resize(m, None, fx=upscale, fy=upscale, interpolation=cv2.INTER_NEAREST)
        contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(out, contours, -1, id_colour(obj.obj_id), 1)
        x, y, w, h = (int(v * upscale) for v in obj.bbox_xywh())
        text = f"{obj.obj_id} {CLASS_NAMES.get(obj.class_id, obj.class_id)[:3]}"
        org = (max(0, x), max(10, y - 2))
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1, cv2.LINE_AA)
    cv2.rectangle(out, (0, 0), (8 * len(label) + 6, 16), (0, 0, 0), -1)
    cv2.putText(out, label, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 0), 1, cv2.LINE_AA)
    return out


def write_preview(dataset_root: str | Path, out_png: str | Path, sequence: str | None = None, frames: int = 8) -> Path:
    """Write a contact sheet of ``frames`` evenly spaced frames of ``sequence`` to ``out_png``.

    ``sequence`` defaults to the first of ``seqmaps/fulltrain.seqmap`` (else the first folder in
    ``image_02``). Masks are tinted per id; ignore regions are hatched grey; each object gets its
    id and class. Returns the PNG's path (written atomically).
    """
    root = Path(dataset_root)
    if frames < 1:
        raise ValueError(f"write_preview: frames must be >= 1, got {frames}")
    name = _pick_sequence(root, sequence)
    paths = sorted((root / "image_02" / name).glob("*.png"))
    if not paths:
        raise DatasetLayoutError(f"{root / 'image_02' / name}: no PNG frames")
    ann = root / "instances_txt" / f"{name}.txt"
    seq = read_mots_txt(ann, validate=False) if ann.is_file() else None
    picks = sorted({paths[int(round(i))] for i in np.linspace(0, len(paths) - 1, min(frames, len(paths)))})
    tiles = []
    for p in picks:
        bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if bgr is None:
            raise DatasetLayoutError(f"{p}: cannot read the frame")
        frame = int(p.stem)
        objs = seq.frames.get(frame, []) if seq is not None else []
        up = max(1, math.ceil(TILE_MIN_WIDTH / bgr.shape[1]))
        tiles.append(render_tile(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), objs, f"{name} frame {frame:06d}", up))
    th, tw = max(t.shape[0] for t in tiles), max(t.shape[1] for t in tiles)
    cols = max(1, min(len(tiles), SHEET_MAX_WIDTH // (tw + 4)))
    rows = math.ceil(len(tiles) / cols)
    sheet = np.full((rows * (th + 4) + 4, cols * (tw + 4) + 4, 3), 30, np.uint8)
    for i, tile in enumerate(tiles):
        r, c = divmod(i, cols)
        y, x = 4 + r * (th + 4), 4 + c * (tw + 4)
        sheet[y:y + tile.shape[0], x:x + tile.shape[1]] = tile
    ok, buf = cv2.imencode(".png", cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"{out_png}: PNG encoding failed")
    out = Path(out_png)
    atomic_write_bytes(out, buf.tobytes())
    return out
