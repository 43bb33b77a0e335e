"""Colours, noise textures, backgrounds, clutter and lighting shared by both built-in datasets.

Everything draws from a ``numpy.random.Generator`` passed in, so a dataset is a pure function of
its seed. Images are ``uint8 [H, W, 3]`` RGB unless a docstring says otherwise; textures are
``float32`` fields around 0 that modulate a base colour multiplicatively.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

# Car body colours roughly in the proportions seen on roads: many greys/whites/blacks, some
# saturated ones. Drawing from a small palette on purpose: similar-looking cars must occur.
CAR_PALETTE: np.ndarray = np.array(
    [
        [200, 30, 30],  # red
        [30, 60, 190],  # blue
        [235, 235, 235],  # white
        [35, 35, 40],  # black
        [160, 165, 170],  # silver
        [230, 190, 30],  # yellow
        [30, 140, 60],  # green
        [120, 40, 140],  # purple
        [240, 120, 20],  # orange
        [20, 160, 180],  # teal
    ],
    dtype=np.float32,
)
CAR_PALETTE_P: np.ndarray = np.array([0.14, 0.13, 0.12, 0.08, 0.1, 0.09, 0.09, 0.08, 0.09, 0.08])

# Clothes are more varied and more saturated than cars; skin tones for heads.
SHIRT_PALETTE: np.ndarray = np.array(
    [
        [220, 40, 60], [40, 90, 220], [250, 210, 40], [60, 180, 70], [240, 240, 240],
        [250, 120, 180], [150, 60, 200], [250, 140, 30], [30, 200, 200], [90, 50, 30],
    ],
    dtype=np.float32,
)
TROUSER_PALETTE: np.ndarray = np.array(
    [[30, 40, 90], [30, 30, 30], [110, 90, 60], [90, 90, 100], [200, 190, 160], [120, 30, 40]],
    dtype=np.float32,
)
SKIN_PALETTE: np.ndarray = np.array(
    [[240, 200, 170], [210, 160, 120], [160, 110, 80], [100, 70, 50]], dtype=np.float32
)


@dataclass(frozen=True)
class Appearance:
    """One track's look, fixed for its life.

    ``colors`` is ``float32 [P, 3]`` RGB in 0..255, one colour per part of the class (car: body,
    window, wheel, light; pedestrian: head, shirt, trousers, shoes). ``texture`` is a
    ``float32 [T, T]`` field in about -1..1, ``texture_amp`` its strength (0.1 = +-10 %), and
    ``stripe`` an optional darker horizontal band fraction for cars (0 = none).
    """

    class_id: int
    colors: np.ndarray
    texture: np.ndarray
    texture_amp: float
    stripe: float


def value_noise(rng: np.random.Generator, height: int, width: int, cell: float, octaves: int = 2) -> np.ndarray:
    """Smooth noise ``float32 [height, width]`` with zero mean and unit-ish std.

    A coarse random grid (one value per ``cell`` pixels) upsampled bilinearly, plus ``octaves - 1``
    finer grids at half amplitude each; cheap (a few cv2.resize calls) and seed-deterministic.
    """
    out = np.zeros((height, width), dtype=np.float32)
    amp, total = 1.0, 0.0
    for _ in range(max(1, octaves)):
        gh = max(2, int(np.ceil(height / cell)) + 1)
        gw = max(2, int(np.ceil(width / cell)) + 1)
        grid = rng.standard_normal((gh, gw), dtype=np.float32)
        out += amp * cv2.resize(grid, (width, height), interpolation=cv2.INTER_LINEAR)
        total += amp
        amp *= 0.5
        cell = max(1.0, cell / 2.0)
    out /= total
    std = float(out.std())
    return out / std if std > 1e-6 else out


def _jitter(rng: np.random.Generator, color: np.ndarray, amount: float) -> np.ndarray:
    return np.clip(color + rng.normal(0.0, amount, size=3), 0, 255).astype(np.float32)


def sample_car_appearance(rng: np.random.Generator, texture_size: int = 32) -> Appearance:
    """A car's look: palette body colour with jitter, dark bluish windows, black wheels."""
    body = _jitter(rng, CAR_PALETTE[rng.choice(len(CAR_PALETTE), p=CAR_PALETTE_P)], 14.0)
    window = _jitter(rng, np.array([40, 55, 80], np.float32), 8.0)
    wheel = _jitter(rng, np.array([20, 20, 22], np.float32), 4.0)
    light = _jitter(rng, np.array([250, 230, 150], np.float32), 6.0)
    texture = value_noise(rng, texture_size, texture_size, cell=float(rng.uniform(4, 10)))
    stripe = float(rng.uniform(0.08, 0.16)) if rng.random() < 0.3 else 0.0
    return Appearance(1, np.stack([body, window, wheel, light]), texture, float(rng.uniform(0.05, 0.14)), stripe)


def sample_pedestrian_appearance(rng: np.random.Generator, texture_size: int = 32) -> Appearance:
    """A pedestrian's look: skin-tone head, saturated shirt, darker trousers, shoes."""
    head = _jitter(rng, SKIN_PALETTE[rng.integers(len(SKIN_PALETTE))], 8.0)
    shirt = _jitter(rng, SHIRT_PALETTE[rng.integers(len(SHIRT_PALETTE))], 18.0)
    trousers = _jitter(rng, TROUSER_PALETTE[rng.integers(len(TROUSER_PALETTE))], 10.0)
    shoes = _jitter(rng, np.array([25, 22, 20], np.float32), 5.0)
    texture = value_noise(rng, texture_size, texture_size, cell=float(rng.uniform(2, 6)))
    return Appearance(2, np.stack([head, shirt, trousers, shoes]), texture, float(rng.uniform(0.06, 0.16)), 0.0)


def sample_appearance(rng: np.random.Generator, class_id: int, texture_size: int = 32) -> Appearance:
    """Draw a look for ``class_id`` (1 car, 2 pedestrian) from its class's distribution."""
    if class_id == 1:
        return sample_car_appearance(rng, texture_size)
    if class_id == 2:
        return sample_pedestrian_appearance(rng, texture_size)
    raise ValueError(f"sample_appearance: class_id must be 1 (car) or 2 (pedestrian), got {class_id}")


def near_twin(rng: np.random.Generator, app: Appearance) -> Appearance:
    """A look that differs from ``app`` only slightly (for identity-switch-prone crossings)."""
    colors = np.clip(app.colors + rng.normal(0.0, 4.0, size=app.colors.shape), 0, 255).astype(np.float32)
    texture = np.roll(app.texture, int(rng.integers(1, app.texture.shape[1])), axis=1)
    return Appearance(app.class_id, colors, texture, app.texture_amp, app.stripe)


def road_background(rng: np.random.Generator, height: int, width: int, horizon: float = 0.42) -> np.ndarray:
    """A road-like scene ``uint8 [height, width, 3]``: sky, a band of buildings, sidewalk, road.

    Kept low in saturation and textured with smooth noise so that objects (saturated colours,
    sharp silhouettes) stand apart from it, while it is not flat (a detector must learn shape).
    ``horizon`` is the row fraction where the road starts.
    """
    h, w = height, width
    img = np.zeros((h, w, 3), dtype=np.float32)
    y_h = int(round(horizon * h))
    rows = np.arange(h, dtype=np.float32)[:, None]
    # Sky: vertical gradient from a pale blue-grey to lighter near the horizon.
    sky_top = np.array([120, 150, 190], np.float32) + rng.normal(0, 10, 3).astype(np.float32)
    sky_bot = np.array([200, 210, 220], np.float32) + rng.normal(0, 8, 3).astype(np.float32)
    t = np.clip(rows / max(1, y_h), 0, 1)[..., None]
    img[:] = (1 - t) * sky_top + t * sky_bot
    # Buildings: blocks of muted colours standing on the horizon, with window grids.
    x = 0
    while x < w:
        bw = int(rng.integers(max(4, w // 16), max(6, w // 5)))
        top = int(y_h - rng.uniform(0.15, 0.38) * h)
        base = np.array([110, 105, 100], np.float32) + rng.normal(0, 18, 3).astype(np.float32)
        img[max(0, top):y_h, x:x + bw] = base
        step = max(3, int(round(h / 40)))
        dark = base * 0.55
        for wy in range(max(0, top) + step // 2 + 1, y_h - step, 2 * step):
            for wx in range(x + step // 2 + 1, min(w, x + bw) - step, 2 * step):
                img[wy:wy + step, wx:wx + step] = dark
        x += bw
    # Sidewalk strip then asphalt, with a slightly lighter lane further away.
    side = max(1, int(0.06 * h))
    img[y_h:y_h + side] = np.array([150, 145, 135], np.float32) + rng.normal(0, 6, 3).astype(np.float32)
    road = np.array([95, 95, 98], np.float32) + rng.normal(0, 6, 3).astype(np.float32)
    depth = np.clip((rows[y_h + side:] - y_h) / max(1, h - y_h), 0, 1)[..., None]
    img[y_h + side:] = road * (1.08 - 0.16 * depth)
    # Lane marks: dashed white lines converging towards the horizon.
    cx = w * float(rng.uniform(0.35, 0.65))
    for lane in (-1.0, 1.0):
        for k in range(8):
            y0 = y_h + side + (h - y_h - side) * (k / 8.0) ** 1.3
            y1 = y_h + side + (h - y_h - side) * ((k + 0.45) / 8.0) ** 1.3
            spread0 = (y0 - y_h) / max(1, h - y_h)
            spread1 = (y1 - y_h) / max(1, h - y_h)
            pts = np.array(
                [
                    [cx + lane * w * 0.45 * spread0 - 1, y0],
                    [cx + lane * w * 0.45 * spread0 + 1, y0],
                    [cx + lane * w * 0.45 * spread1 + 2, y1],
                    [cx + lane * w * 0.45 * spread1 - 2, y1],
                ],
                dtype=np.int32,
            )
            cv2.fillConvexPoly(img, pts, (225.0, 225.0, 215.0))
    # Fine and coarse grain everywhere (asphalt, facades, clouds).
    grain = 1.0 + 0.06 * value_noise(rng, h, w, cell=max(2.0, w / 64), octaves=3)[..., None]
    img *= grain
    return np.clip(img, 0, 255).astype(np.uint8)


def clutter_texture(rng: np.random.Generator, height: int, width: int, blobs: int | None = None) -> np.ndarray:
    """Busy ``uint8 [height, width, 3]`` texture of many small coloured boxes and ellipses.

    Painted inside ignore regions: it looks like a crowd of unlabelled things (parked cars, bikes,
    people in the distance), so a detector sees object-like pixels there that it is not scored on.
    """
    img = np.full((height, width, 3), 90, dtype=np.uint8)
    n = blobs if blobs is not None else max(12, height * width // 60)
    xs = rng.integers(0, width, n)
    ys = rng.integers(0, height, n)
    sizes = rng.integers(2, max(3, min(height, width) // 6 + 3), (n, 2))
    colours = rng.integers(20, 250, (n, 3))
    kinds = rng.random(n)
    for i in range(n):
        colour = tuple(int(c) for c in colours[i])
        if kinds[i] < 0.5:
            cv2.rectangle(img, (int(xs[i]), int(ys[i])), (int(xs[i] + sizes[i, 0]), int(ys[i] + sizes[i, 1])), colour, -1)
        else:
            cv2.ellipse(img, (int(xs[i]), int(ys[i])), (int(sizes[i, 0]), int(sizes[i, 1] // 2 + 1)), 0, 0, 360, colour, -1)
    return img


def illumination_gains(rng: np.random.Generator, frames: int, amplitude: float = 0.08) -> np.ndarray:
    """Per-frame RGB gains ``float32 [frames, 3]``: a slow global drift plus a faint colour cast.

    ``1 + amplitude * sin(2 pi t / period + phase)`` with a period longer than the typical window,
    so neighbouring frames differ a little and far-apart frames noticeably.
    """
    t = np.arange(frames, dtype=np.float32)[:, None]
    period = float(rng.uniform(40.0, 120.0))
    phase = float(rng.uniform(0.0, 2 * np.pi))
    cast_phase = rng.uniform(0.0, 2 * np.pi, size=3).astype(np.float32)
    gains = 1.0 + amplitude * np.sin(2 * np.pi * t / period + phase)
    gains = gains + 0.25 * amplitude * np.sin(2 * np.pi * t / (1.7 * period) + cast_phase[None, :])
    return gains.astype(np.float32)


def finish_frame(rng: np.random.Generator, frame: np.ndarray, gain: np.ndarray, noise_sigma: float) -> np.ndarray:
    """Apply an RGB ``gain [3]`` and Gaussian sensor noise (std in 0..255 units); ``uint8 [H, W, 3]`` out."""
    out = frame.astype(np.float32) * gain[None, None, :]
    if noise_sigma > 0:
        out += rng.standard_normal(out.shape, dtype=np.float32) * np.float32(noise_sigma)
    return np.clip(out, 0, 255).astype(np.uint8)
