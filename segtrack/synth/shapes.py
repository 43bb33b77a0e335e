"""Car and pedestrian sprites for the procedural dataset: a silhouette mask and its colours.

A sprite is drawn at its current pixel size every frame (objects grow as they come nearer), on a
small canvas with OpenCV's integer rasteriser, so it costs microseconds. The per-track texture is
resized onto the sprite, so it moves and scales with the object.
"""

from __future__ import annotations

import cv2
import numpy as np

from segtrack.synth.textures import Appearance


def _shade(rgb: np.ndarray, app: Appearance, mask: np.ndarray) -> np.ndarray:
    """Modulate ``rgb float32 [h, w, 3]`` by the track's texture, resized to the sprite."""
    h, w = mask.shape
    tex = cv2.resize(app.texture, (w, h), interpolation=cv2.INTER_LINEAR)
    rgb *= (1.0 + app.texture_amp * tex)[..., None]
    return np.clip(rgb, 0, 255)


def car_sprite(width: int, height: int, app: Appearance, facing: int) -> tuple[np.ndarray, np.ndarray]:
    """A side-view car: body box with rounded ends, a narrower cabin with windows, two wheels.

    Returns ``(mask bool [height, width], rgb float32 [height, width, 3])``. ``facing`` is +1
    (driving right) or -1 (left); the cabin sits towards the rear and the headlight at the front,
    so direction is visible.
    """
    w, h = max(4, int(width)), max(3, int(height))
    mask = np.zeros((h, w), np.uint8)
    part = np.zeros((h, w), np.uint8)  # 0 body, 1 window, 2 wheel, 3 light
    r = max(1, int(round(0.12 * h)))
    body_top, body_bot = int(0.42 * h), int(0.86 * h)
    # Body with rounded corners: two rectangles and four discs.
    cv2.rectangle(mask, (r, body_top), (w - 1 - r, body_bot), 1, -1)
    cv2.rectangle(mask, (0, body_top + r), (w - 1, body_bot - r), 1, -1)
    for cx, cy in ((r, body_top + r), (w - 1 - r, body_top + r), (r, body_bot - r), (w - 1 - r, body_bot - r)):
        cv2.circle(mask, (cx, cy), r, 1, -1)
    # Cabin: trapezoid, towards the rear (left when facing right; flipped at the end).
    cab = np.array(
        [[0.18 * w, body_top + 1], [0.30 * w, 0.06 * h], [0.66 * w, 0.06 * h], [0.80 * w, body_top + 1]],
        dtype=np.int32,
    )
    cv2.fillConvexPoly(mask, cab, 1)
    inset = max(1, int(round(0.08 * h)))
    win = np.array(
        [
            [0.18 * w + 2 * inset, body_top - 0],
            [0.30 * w + inset, 0.06 * h + inset],
            [0.66 * w - inset, 0.06 * h + inset],
            [0.80 * w - 2 * inset, body_top - 0],
        ],
        dtype=np.int32,
    )
    cv2.fillConvexPoly(part, win, 1)
    pillar_x = int(0.49 * w)
    part[:, max(0, pillar_x - max(1, w // 40)):pillar_x + max(1, w // 40)] = 0
    # Wheels stick out below the body.
    wr = max(2, int(round(0.17 * h)))
    wy = min(h - 1 - wr, int(0.80 * h))
    for wx in (int(0.22 * w), int(0.78 * w)):
        cv2.circle(mask, (wx, wy), wr, 1, -1)
        cv2.circle(part, (wx, wy), wr, 2, -1)
        cv2.circle(part, (wx, wy), max(1, wr // 2), 0, -1)  # rim in body colour
    # Headlight at the front end.
    lh = max(1, int(round(0.1 * h)))
    part[body_top + r:body_top + r + lh, w - max(2, w // 16):w] = 3
    if app.stripe > 0:
        s0 = int(body_top + 0.45 * (body_bot - body_top))
        s1 = s0 + max(1, int(app.stripe * h))
        stripe = (part[s0:s1] == 0) & (mask[s0:s1] > 0)
        part[s0:s1][stripe] = 1
    if facing < 0:
        mask, part = mask[:, ::-1], part[:, ::-1]
    m = mask.astype(bool)
    part = np.where(m, part, 0)
    rgb = app.colors[part].astype(np.float32)
    return m, _shade(rgb, app, m)


def pedestrian_sprite(width: int, height: int, app: Appearance, phase: float) -> tuple[np.ndarray, np.ndarray]:
    """A walking person: round head, torso with arms, two legs swinging with ``phase`` (radians).

    Returns ``(mask bool [height, width], rgb float32 [height, width, 3])``; parts are head,
    shirt (torso and arms), trousers (legs) and shoes.
    """
    w, h = max(3, int(width)), max(6, int(height))
    mask = np.zeros((h, w), np.uint8)
    part = np.zeros((h, w), np.uint8)  # 0 head, 1 shirt, 2 trousers, 3 shoes
    hr = max(1, int(round(min(0.11 * h, 0.32 * w))))
    cx = w // 2
    cv2.circle(mask, (cx, hr), hr, 1, -1)
    torso_top, torso_bot = 2 * hr, int(0.58 * h)
    tw = max(1, int(round(0.3 * w)))
    cv2.rectangle(mask, (cx - tw, torso_top), (cx + tw, torso_bot), 1, -1)
    cv2.rectangle(part, (cx - tw, torso_top), (cx + tw, torso_bot), 1, -1)
    swing = float(np.sin(phase))
    arm = max(1, int(round(0.1 * w)))
    for side in (-1, 1):
        ax = cx + side * (tw + arm)
        hand = (int(ax + side * 0.12 * w * swing * side), int(0.55 * h))
        cv2.line(mask, (ax, torso_top + arm), hand, 1, arm * 2)
        cv2.line(part, (ax, torso_top + arm), hand, 1, arm * 2)
    leg = max(1, int(round(0.13 * w)))
    for side in (-1, 1):
        hip = (cx + side * leg, torso_bot)
        foot = (int(cx + side * leg + side * 0.28 * w * swing), h - 1 - leg)
        cv2.line(mask, hip, foot, 1, leg * 2)
        cv2.line(part, hip, foot, 2, leg * 2)
        cv2.circle(mask, foot, leg, 1, -1)
        cv2.circle(part, foot, leg, 3, -1)
    m = mask.astype(bool)
    part = np.where(m, part, 0)
    rgb = app.colors[part].astype(np.float32)
    return m, _shade(rgb, app, m)
