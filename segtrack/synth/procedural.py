"""The procedural dataset: textured car and pedestrian sprites moving over a road-like scene.

It is the embedded default of the demo and the tests, so it must be learnable from scratch on two
CPU cores in minutes (strong class-specific shapes and colours, reasonably large objects), yet
carry what makes tracking hard: entries and exits at the borders, stops, turns, occlusions with a
depth order, ignore regions with clutter, and look-alike pairs that cross (a tracker that links by
position or by colour alone switches their ids).

Geometry: a flat ground plane seen from the side. An object stands at a ground row ``y`` (its
bottom edge); rows further down are nearer, so they draw larger and own the pixels they share with
objects further up (painter's order by ``y``). Masks are therefore disjoint by construction.

Determinism: sequence ``i`` draws everything from ``numpy.random.default_rng([seed, i])``, and the
files carry no timestamps, so the same arguments give the same bytes.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from segtrack.data import CAR, IGNORE, IGNORE_ID, PEDESTRIAN, MotsObject, SeqmapEntry
from segtrack.synth.layout import objects_from_idmap, write_annotations, write_frame, write_metadata, write_seqmaps
from segtrack.synth.shapes import car_sprite, pedestrian_sprite
from segtrack.synth.textures import (
    Appearance,
    clutter_texture,
    finish_frame,
    illumination_gains,
    near_twin,
    road_background,
    sample_appearance,
)
from segtrack.utils.atomic import atomic_directory


@dataclass
class ProceduralOptions:
    """Tunable knobs of the procedural dataset (pass any of them to ``generate_procedural``).

    Sizes are fractions of the image so the scene looks the same at any resolution; at the default
    128x256 cars are about 24-60 px wide and pedestrians 10-20 x 28-50 px.
    """

    min_objects: int = 1  # fewer alive objects than this forces an entry at once
    max_objects: int = 6  # never more objects alive at a time
    spawn_prob: float = 0.12  # chance per frame of an entry while below the sequence's target count
    pedestrian_fraction: float = 0.4  # share of new objects that are pedestrians
    car_width: tuple[float, float] = (0.17, 0.235)  # car width / image width, at the nearest row
    car_aspect: tuple[float, float] = (2.0, 2.5)  # car width / height
    pedestrian_height: tuple[float, float] = (0.34, 0.39)  # pedestrian height / image height, nearest row
    pedestrian_aspect: tuple[float, float] = (0.36, 0.42)  # pedestrian width / height
    car_far_scale: float = 0.55  # size factor at the furthest ground row (1.0 at the nearest)
    pedestrian_far_scale: float = 0.65
    car_speed: tuple[float, float] = (0.006, 0.014)  # image widths per frame
    pedestrian_speed: tuple[float, float] = (0.0015, 0.0045)
    turn_prob: float = 0.3  # chance that a track turns once during its life
    turn_angle: tuple[float, float] = (0.25, 0.6)  # total heading change of a turn, radians
    stop_prob: float = 0.25  # chance that a track stops once (speed ramps to 0 and back)
    stop_frames: tuple[int, int] = (4, 14)
    ignore_prob: float = 0.5  # chance that a sequence has a clutter patch (class 10, id 10000)
    twin_prob: float = 0.6  # chance that a sequence has a look-alike pair that crosses
    noise_sigma: float = 3.0  # sensor noise std, 0..255 units
    drift: float = 0.07  # illumination drift amplitude (relative gain)
    min_visible: int = 10  # visible remnants below this many pixels are not annotated
    horizon: float = 0.42  # row fraction where the road starts
    ground: tuple[float, float] = (0.6, 0.98)  # rows (fractions) where objects can stand

    @classmethod
    def from_kwargs(cls, options: dict[str, Any]) -> "ProceduralOptions":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(options) - names)
        if unknown:
            raise ValueError(f"generate_procedural: unknown option(s) {unknown}; known: {sorted(names)}")
        opts = cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in options.items()})
        if not 1 <= opts.min_objects <= opts.max_objects:
            raise ValueError(f"options: need 1 <= min_objects <= max_objects, got {opts.min_objects}, {opts.max_objects}")
        if not 0.0 <= opts.pedestrian_fraction <= 1.0:
            raise ValueError(f"options: pedestrian_fraction must be in [0, 1], got {opts.pedestrian_fraction}")
        if not 0.0 < opts.ground[0] < opts.ground[1] <= 1.0:
            raise ValueError(f"options: ground must be two row fractions 0 < a < b <= 1, got {opts.ground}")
        if opts.min_visible < 1:
            raise ValueError(f"options: min_visible must be >= 1, got {opts.min_visible}")
        return opts


@dataclass
class _Track:
    """One simulated object: its identity, look, motion parameters and per-frame states."""

    index: int  # 1-based index into the sequence's id map
    obj_id: int
    class_id: int
    app: Appearance
    base_w: float  # size at the nearest ground row
    base_h: float
    x: float  # bottom centre, pixels
    y: float
    speed: float  # pixels per frame
    heading: float  # radians, 0 = right, pi/2 = down (nearer)
    turn_at: int = -1
    turn_rate: float = 0.0
    turn_len: int = 0
    stop_at: int = -1
    stop_len: int = 0
    phase: float = 0.0
    entered: bool = False  # has been at least partly inside the frame
    born: int = 0  # frame of creation
    patience: int = 1 << 30  # frames it may spend outside before entering, then it is dropped
    twin_of: int = 0
    states: dict[int, tuple[float, float, int, int, int, float]] = field(default_factory=dict)  # x, y, w, h, facing, phase


class _Scene:
    """The motion simulation of one sequence (no pixels): which object is where in each frame."""

    def __init__(self, rng: np.random.Generator, frames: int, height: int, width: int, opts: ProceduralOptions) -> None:
        self.rng, self.frames, self.h, self.w, self.opts = rng, frames, height, width, opts
        self.g0, self.g1 = opts.ground[0] * height, opts.ground[1] * height
        self.tracks: list[_Track] = []
        self.alive: list[_Track] = []
        self.next_inst = {CAR: 1, PEDESTRIAN: 1}
        self.target = int(rng.integers(max(2, opts.min_objects), opts.max_objects + 1))

    def scale_at(self, track: _Track, y: float) -> float:
        far = self.opts.car_far_scale if track.class_id == CAR else self.opts.pedestrian_far_scale
        t = float(np.clip((y - self.g0) / max(1.0, self.g1 - self.g0), 0.0, 1.0))
        return far + (1.0 - far) * t

    def size_at(self, track: _Track, y: float) -> tuple[int, int]:
        s = self.scale_at(track, y)
        return max(4, int(round(track.base_w * s))), max(6, int(round(track.base_h * s)))

    def new_track(self, class_id: int, app: Appearance | None = None) -> _Track:
        rng, o = self.rng, self.opts
        if class_id == CAR:
            bw = rng.uniform(*o.car_width) * self.w
            bh = bw / rng.uniform(*o.car_aspect)
            speed = rng.uniform(*o.car_speed) * self.w
        else:
            bh = rng.uniform(*o.pedestrian_height) * self.h
            bw = bh * rng.uniform(*o.pedestrian_aspect)
            speed = rng.uniform(*o.pedestrian_speed) * self.w
        inst = self.next_inst[class_id]
        self.next_inst[class_id] += 1
        track = _Track(
            index=len(self.tracks) + 1,
            obj_id=class_id * 1000 + inst,
            class_id=class_id,
            app=app if app is not None else sample_appearance(rng, class_id),
            base_w=float(bw),
            base_h=float(bh),
            x=0.0,
            y=float(rng.uniform(self.g0, self.g1)),
            speed=float(speed),
            heading=0.0,
            phase=float(rng.uniform(0, 2 * np.pi)),
        )
        self.tracks.append(track)
        self.alive.append(track)
        return track

    def _random_class(self) -> int:
        return PEDESTRIAN if self.rng.random() < self.opts.pedestrian_fraction else CAR

    def _plan_life(self, track: _Track, start: int) -> None:
        """Optional turn and stop, at random frames of the remaining sequence."""
        rng, o = self.rng, self.opts
        if rng.random() < o.turn_prob:
            track.turn_at = int(rng.integers(start, self.frames))
            track.turn_len = int(rng.integers(6, 16))
            track.turn_rate = float(rng.choice([-1, 1]) * rng.uniform(*o.turn_angle) / track.turn_len)
        if rng.random() < o.stop_prob:
            track.stop_at = int(rng.integers(start, self.frames))
            track.stop_len = int(rng.integers(o.stop_frames[0], o.stop_frames[1] + 1))

    def _heading(self, class_id: int, leftwards: bool) -> float:
        base = np.pi if leftwards else 0.0
        spread = 0.12 if class_id == CAR else 0.5
        return float(base + self.rng.normal(0.0, spread))

    def spawn_inside(self, start: int) -> None:
        track = self.new_track(self._random_class())
        track.x = float(self.rng.uniform(0.1, 0.9) * self.w)
        track.heading = self._heading(track.class_id, bool(self.rng.random() < 0.5))
        self._plan_life(track, start)

    def spawn_entering(self, start: int) -> None:
        track = self.new_track(self._random_class())
        track.born, track.patience = start, 20
        w, _ = self.size_at(track, track.y)
        from_left = bool(self.rng.random() < 0.5)
        # Start with a sliver inside the frame so the entry is visible from the first frame.
        track.x = float(-w / 2 + 2) if from_left else float(self.w + w / 2 - 2)
        track.heading = self._heading(track.class_id, leftwards=not from_left)
        self._plan_life(track, start)

    def spawn_twins(self) -> None:
        """Two look-alikes of one class on nearly the same row, crossing mid-sequence."""
        rng = self.rng
        class_id = CAR if rng.random() < 0.7 else PEDESTRIAN
        a = self.new_track(class_id)
        b = self.new_track(class_id, app=near_twin(rng, a.app))
        b.base_w, b.base_h, b.speed = a.base_w * rng.uniform(0.97, 1.03), a.base_h * rng.uniform(0.97, 1.03), a.speed
        b.y = float(np.clip(a.y + rng.uniform(-0.03, 0.03) * self.h, self.g0, self.g1))
        t_meet = rng.uniform(0.35, 0.65) * self.frames
        xc = rng.uniform(0.3, 0.7) * self.w
        a.x, a.heading = xc - a.speed * t_meet, 0.0
        b.x, b.heading = xc + b.speed * t_meet, float(np.pi)
        a.twin_of, b.twin_of = b.obj_id, a.obj_id

    def _step(self, track: _Track, t: int) -> None:
        speed = track.speed
        if track.stop_at >= 0 and track.stop_at <= t < track.stop_at + track.stop_len + 6:
            # Ramp down over 3 frames, hold, ramp up over 3 frames.
            k = t - track.stop_at
            if k < 3:
                speed *= 1.0 - (k + 1) / 3.0
            elif k < track.stop_len + 3:
                speed = 0.0
            else:
                speed *= (k - track.stop_len - 2) / 4.0
        if track.turn_at >= 0 and track.turn_at <= t < track.turn_at + track.turn_len:
            track.heading += track.turn_rate
        track.x += speed * math.cos(track.heading)
        track.y += speed * math.sin(track.heading)
        if not self.g0 <= track.y <= self.g1:
            # Bounce off the ends of the ground band (kerb and bottom of the image).
            track.y = float(np.clip(track.y, self.g0, self.g1))
            track.heading = -track.heading
        w, h = self.size_at(track, track.y)
        track.phase += speed / max(1.0, 0.12 * h)

    def _inside(self, track: _Track) -> bool:
        w, _ = self.size_at(track, track.y)
        return track.x + w / 2 > 0 and track.x - w / 2 < self.w

    def run(self) -> list[_Track]:
        rng, o = self.rng, self.opts
        twins = rng.random() < o.twin_prob and o.max_objects >= 2
        if twins:
            self.spawn_twins()
        for _ in range(int(rng.integers(o.min_objects, max(o.min_objects, self.target - 2 * twins) + 1))):
            if len(self.alive) < o.max_objects:
                self.spawn_inside(0)
        for t in range(self.frames):
            if t > 0:
                for track in self.alive:
                    self._step(track, t)
            still: list[_Track] = []
            for track in self.alive:
                inside = self._inside(track)
                if inside:
                    track.entered = True
                    w, h = self.size_at(track, track.y)
                    facing = 1 if math.cos(track.heading) >= 0 else -1
                    track.states[t] = (track.x, track.y, w, h, facing, track.phase)
                    still.append(track)
                elif not track.entered and t - track.born < track.patience:
                    still.append(track)  # not yet in: keep coming (twins start far outside)
                # else: it has left through a border; its id is never reused.
            self.alive = still
            if len(self.alive) < o.min_objects or (
                len(self.alive) < min(self.target, o.max_objects) and rng.random() < o.spawn_prob
            ):
                if t + 1 < self.frames:
                    self.spawn_entering(t + 1)
        return self.tracks


def _ignore_region(rng: np.random.Generator, height: int, width: int, horizon: float) -> np.ndarray:
    """A clutter patch ``bool [H, W]``: a rounded blob on the far side of the road."""
    mask = np.zeros((height, width), np.uint8)
    rw = int(rng.uniform(0.12, 0.25) * width)
    rh = int(rng.uniform(0.1, 0.2) * height)
    cx = int(rng.uniform(0.1, 0.9) * width)
    cy = int((horizon + rng.uniform(0.0, 0.12)) * height)
    cv2.ellipse(mask, (cx, cy), (rw // 2, rh // 2), 0, 0, 360, 1, -1)
    cv2.rectangle(mask, (cx - rw // 3, cy - rh // 2), (cx + rw // 3, cy + rh // 2), 1, -1)
    return mask.astype(bool)


def _paste(canvas: np.ndarray, idmap: np.ndarray, sprite_mask: np.ndarray, sprite_rgb: np.ndarray, left: int, top: int, index: int) -> None:
    """Paint a sprite with its top-left corner at ``(left, top)``, clipped to the canvas."""
    h, w = sprite_mask.shape
    H, W = idmap.shape
    x0, y0, x1, y1 = max(0, left), max(0, top), min(W, left + w), min(H, top + h)
    if x0 >= x1 or y0 >= y1:
        return
    m = sprite_mask[y0 - top:y1 - top, x0 - left:x1 - left]
    canvas[y0:y1, x0:x1][m] = sprite_rgb[y0 - top:y1 - top, x0 - left:x1 - left][m]
    idmap[y0:y1, x0:x1][m] = index


def render_sequence(
    root: Path, name: str, rng: np.random.Generator, frames: int, height: int, width: int, opts: ProceduralOptions
) -> dict[str, Any]:
    """Simulate and render one sequence into ``root``; returns its statistics for ``synth.json``."""
    tracks = _Scene(rng, frames, height, width, opts).run()
    background = road_background(rng, height, width, opts.horizon)
    ignore = _ignore_region(rng, height, width, opts.horizon) if rng.random() < opts.ignore_prob else None
    ignore_index = len(tracks) + 1
    if ignore is not None:
        background[ignore] = clutter_texture(rng, height, width)[ignore]
    gains = illumination_gains(rng, frames, opts.drift)
    index_to_obj = {t.index: (t.obj_id, t.class_id) for t in tracks}
    index_to_obj[ignore_index] = (IGNORE_ID, IGNORE)
    objects: list[MotsObject] = []
    masks = {CAR: 0, PEDESTRIAN: 0}
    for t in range(frames):
        canvas = background.astype(np.float32)
        idmap = np.zeros((height, width), np.int32)
        if ignore is not None:
            idmap[ignore] = ignore_index
        present = [(tr.states[t], tr) for tr in tracks if t in tr.states]
        present.sort(key=lambda s: (s[0][1], s[1].index))  # far (small y) first: nearer paints over
        for (x, y, w, h, facing, phase), tr in present:
            if tr.class_id == CAR:
                m, rgb = car_sprite(w, h, tr.app, facing)
            else:
                m, rgb = pedestrian_sprite(w, h, tr.app, phase)
            _paste(canvas, idmap, m, rgb, int(round(x - w / 2)), int(round(y - h)), tr.index)
        frame_objs = objects_from_idmap(t, idmap, index_to_obj, min_area=opts.min_visible)
        for o in frame_objs:
            if o.class_id in masks:
                masks[o.class_id] += 1
        objects.extend(frame_objs)
        write_frame(root, name, t, finish_frame(rng, canvas, gains[t], opts.noise_sigma))
    write_annotations(root, name, objects)
    annotated = {o.obj_id for o in objects if o.class_id != IGNORE}
    return {
        "frames": frames,
        "car_tracks": sum(1 for i in annotated if i // 1000 == CAR),
        "pedestrian_tracks": sum(1 for i in annotated if i // 1000 == PEDESTRIAN),
        "car_masks": masks[CAR],
        "pedestrian_masks": masks[PEDESTRIAN],
        "ignore_region": ignore is not None,
        "crossing_twins": sorted({tuple(sorted((t.obj_id, t.twin_of))) for t in tracks if t.twin_of}),
    }


def split_names(names: list[str], val_sequences: int | None = None) -> tuple[list[str], list[str]]:
    """The last ``val_sequences`` sequences are val (default ``max(1, n // 4)``), the rest train."""
    n_val = max(1, len(names) // 4) if val_sequences is None else val_sequences
    if not 1 <= n_val <= len(names):
        raise ValueError(f"generate_procedural: val_sequences must be between 1 and sequences ({len(names)}), got {n_val}")
    return names[:-n_val], names[-n_val:]


def generate_procedural(
    out_dir: str | Path,
    sequences: int = 4,
    frames: int = 40,
    height: int = 128,
    width: int = 256,
    seed: int = 0,
    overwrite: bool = False,
    val_sequences: int | None = None,
    **options: Any,
) -> Path:
    """Render the procedural dataset into ``out_dir`` (KITTI MOTS layout) and return its path.

    Sequences are named ``0000``, ``0001``, ...; the last ``val_sequences`` (default
    ``max(1, sequences // 4)``) form the val split, the rest train (``train.seqmap`` is not written when that leaves it empty, i.e. for a
    single sequence); ``fulltrain`` lists all. ``options`` are :class:`ProceduralOptions` fields.
    The folder is built in a temporary sibling and moved into place at the end; an existing
    ``out_dir`` raises ``FileExistsError`` unless ``overwrite``.
    """
    opts = ProceduralOptions.from_kwargs(options)
    for arg, value, low in (("sequences", sequences, 1), ("frames", frames, 1), ("height", height, 32), ("width", width, 32)):
        if not isinstance(value, (int, np.integer)) or value < low:
            raise ValueError(f"generate_procedural: {arg} must be an integer >= {low}, got {value!r}")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"generate_procedural: seed must be a non-negative integer, got {seed!r}")
    if val_sequences is not None and not isinstance(val_sequences, (int, np.integer)):
        raise ValueError(f"generate_procedural: val_sequences must be an integer, got {val_sequences!r}")
    names = [f"{i:04d}" for i in range(sequences)]
    train, val = split_names(names, val_sequences)
    entries = {n: SeqmapEntry(n, 0, frames - 1) for n in names}
    out = Path(out_dir)
    with atomic_directory(out, overwrite=overwrite) as tmp:
        stats: dict[str, Any] = {}
        for i, name in enumerate(names):
            rng = np.random.default_rng([int(seed), i])
            stats[name] = render_sequence(tmp, name, rng, frames, height, width, opts)
        write_seqmaps(
            tmp,
            {"train": [entries[n] for n in train], "val": [entries[n] for n in val], "fulltrain": list(entries.values())},
        )
        meta = {
            "kind": "procedural",
            "seed": int(seed),
            "sequences": sequences,
            "val_sequences": len(val),
            "frames": frames,
            "height": height,
            "width": width,
            "options": {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(opts).items()},
            "splits": {"train": train, "val": val},
            "stats": stats,
        }
        write_metadata(tmp, meta, _readme(meta))
    return out


def _readme(meta: dict[str, Any]) -> str:
    cars = sum(s["car_tracks"] for s in meta["stats"].values())
    peds = sum(s["pedestrian_tracks"] for s in meta["stats"].values())
    return (
        "# segtrack procedural MOTS dataset\n\n"
        f"Made by `segtrack synth procedural --sequences {meta['sequences']} --val-sequences {meta['val_sequences']} "
        f"--frames {meta['frames']} "
        f"--height {meta['height']} --width {meta['width']} --seed {meta['seed']}` "
        "(all parameters in `synth.json`).\n\n"
        "KITTI MOTS layout: `image_02/<seq>/<frame:06d>.png`, `instances_txt/<seq>.txt` "
        "(class 1 car, 2 pedestrian, 10 ignore with id 10000), `seqmaps/{train,val,fulltrain}.seqmap`.\n\n"
        f"{cars} car tracks and {peds} pedestrian tracks; train: {' '.join(meta['splits']['train']) or '-'}; "
        f"val: {' '.join(meta['splits']['val'])}.\n"
        "Synthetic data, free to use.\n"
    )
