"""Stage 4: the blob tracker with the mean-shift cue, fused in one EKF per target (Sections 3-6 of
"Combining Multiple Tracking Modalities for Vehicle Tracking in Traffic Intersections").

Every frame, :meth:`ClassicTracker.update`:

1. predicts every target with its :class:`~segtrack.classic.ekf.PlaneEKF` (box = predicted
   centre and the target's smoothed size);
2. associates regions with targets: ``hungarian`` (one-to-one on ``1 - box IoU``, gated by
   ``min_iou`` or the centre's Mahalanobis ``gate``) or ``jpda`` (joint probabilistic weights,
   :func:`~segtrack.classic.jpda.jpda_weights`; each target's main region is its most likely
   one, and two targets may share one);
3. finds *merges*: a confirmed target left without a region whose predicted box lies at least
   ``merge_overlap`` inside a region shares that region; a shared region's pixels are split
   between its targets by their predicted boxes (a pixel inside several goes to the box that
   reaches lowest in the frame: in a road scene the nearer object hides the other);
4. finds *fragments*: a region nobody took that lies at least ``absorb_overlap`` inside the
   predicted box of a target with a region of its own is part of that target (a region split by
   an occluder), so it does not start a new target;
5. updates each target's EKF sequentially with its cues: the region's centre (noise grows with
   the region's relative area change, the paper's Section 6; not for a shared region, whose
   centre belongs to no one target) and, with ``mean_shift``, the mean-shift centre of its colour
   model (:mod:`segtrack.classic.meanshift`) - the cue that carries a target through a merge;
6. starts a tentative target for every remaining region; a target is output (a
   :class:`segtrack.tracking.TrackedObject`) once it has been matched in ``n_init`` consecutive
   frames, and deleted when tentative and missed, or confirmed and missed for more than
   ``keep_alive`` frames. With ``backfill`` the frames a target was tentative in are output too
   once it is confirmed (:attr:`ClassicTracker.backfilled`; :class:`DelayedFrames` holds the
   written output back ``n_init - 1`` frames for them), so a confirmed object is not missing
   its first frames, while a region seen fewer than ``n_init`` frames is still never output.

Output masks are regions or parts of one, so they are disjoint. Ids start at 1 per tracker and
are never reused. The class of a target is the majority of its own regions' classes.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
from scipy.optimize import linear_sum_assignment

from segtrack.classic.blobs import Blob, merge_blobs
from segtrack.classic.config import TrackerSettings
from segtrack.classic.ekf import PlaneEKF
from segtrack.classic.jpda import jpda_weights
from segtrack.classic.meanshift import locate, target_model
from segtrack.tracking.output import TrackedObject

_INVALID = 1e6
#: Initial velocity std (pixels / frame): unknown, so wide enough for any object in frame.
_VELOCITY_STD = 10.0


class ClassicTrack:
    """One target: EKF state, smoothed box size, colour model, class votes and life cycle."""

    def __init__(self, track_id: int, blob: Blob, mean: np.ndarray, cov: np.ndarray, model: np.ndarray | None) -> None:
        self.track_id = track_id
        self.mean, self.cov = mean, cov
        self.size = np.array([blob.box[2] - blob.box[0], blob.box[3] - blob.box[1]], np.float64)
        self.area = float(blob.area)
        self.model = model
        self.votes: Counter[int] = Counter({blob.class_id: 1})
        self.first_class = blob.class_id
        self.hits = 1
        self.frames = 1
        self.misses = 0
        self.confirmed = False
        self.mask: np.ndarray | None = blob.mask
        self.box = blob.box.copy()
        #: (mask, box) of each frame matched while tentative (kept only with ``backfill``).
        self.tentative: list[tuple[np.ndarray, np.ndarray]] = [(blob.mask, self.box)]

    @property
    def class_id(self) -> int:
        best = max(self.votes.values())
        # Ties go to the first vote (Counter keeps insertion order, but be explicit).
        return self.first_class if self.votes[self.first_class] == best else max(self.votes, key=self.votes.__getitem__)


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU ``[N, M]`` of x1y1x2y2 boxes ``a [N, 4]`` and ``b [M, 4]``."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    iw = np.clip(np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0]), 0, None)
    ih = np.clip(np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1]), 0, None)
    inter = iw * ih
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def box_coverage(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Share ``[N, M]`` of each box of ``a`` that lies inside each box of ``b``."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    iw = np.clip(np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0]), 0, None)
    ih = np.clip(np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1]), 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    return iw * ih / np.maximum(area_a[:, None], 1e-12)


def split_region(mask: np.ndarray, boxes: np.ndarray) -> list[np.ndarray]:
    """Split ``mask`` (``bool [H, W]``) between predicted ``boxes [K, 4]``: one disjoint ``bool [H, W]`` each.

    A pixel goes to the box it lies in, or the nearest one (distance outside a box in units of
    that box's size); inside several, to the box whose bottom edge is lowest.
    """
    ys, xs = np.nonzero(mask)
    out = [np.zeros_like(mask) for _ in range(len(boxes))]
    if ys.size == 0:
        return out
    px, py = xs + 0.5, ys + 0.5
    dist = np.empty((len(boxes), ys.size))
    for k, (x1, y1, x2, y2) in enumerate(np.asarray(boxes, dtype=np.float64)):
        w, h = max(x2 - x1, 1.0), max(y2 - y1, 1.0)
        dx = np.maximum(np.maximum(x1 - px, px - x2), 0.0) / w
        dy = np.maximum(np.maximum(y1 - py, py - y2), 0.0) / h
        dist[k] = dx + dy
    # Ties (inside several boxes) to the lowest bottom edge, then to the first box.
    rank = np.argsort(np.argsort(-np.asarray(boxes)[:, 3], kind="stable"), kind="stable")
    winner = np.argmin(dist + rank[:, None] * 1e-9, axis=0)
    for k in range(len(boxes)):
        sel = winner == k
        out[k][ys[sel], xs[sel]] = True
    return out


def tight_box(mask: np.ndarray) -> np.ndarray:
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    return np.array([cols[0], rows[0], cols[-1] + 1, rows[-1] + 1], np.float32)


class ClassicTracker:
    """Targets of one sequence (see the module docstring). ``homography``: image -> ground plane, or ``None``."""

    def __init__(self, cfg: TrackerSettings, homography: np.ndarray | None = None) -> None:
        self.cfg = cfg
        self.ekf = PlaneEKF(homography, cfg.acceleration_std)
        self.tracks: list[ClassicTrack] = []
        self._next_id = 1
        #: After :meth:`update`, with ``backfill``: ``(frames_ago, object)`` for every frame before this
        #: one in which a target confirmed in this frame was matched while tentative.
        self.backfilled: list[tuple[int, TrackedObject]] = []

    @property
    def lag(self) -> int:
        """Frames by which :attr:`backfilled` objects reach back: ``n_init - 1`` with ``backfill``, else 0."""
        return self.cfg.n_init - 1 if self.cfg.backfill else 0

    def _blob_noise(self, track: ClassicTrack | None, blob: Blob) -> np.ndarray:
        change = 0.0 if track is None else abs(blob.area - track.area) / max(track.area, 1.0)
        std = self.cfg.blob_std + self.cfg.area_change_std * change
        return np.eye(2) * std ** 2

    def _predicted_box(self, track: ClassicTrack) -> np.ndarray:
        (cx, cy), _ = self.ekf.measure(track.mean)
        w, h = track.size
        return np.array([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2])

    def update(self, image: np.ndarray, blobs: list[Blob]) -> list[TrackedObject]:
        """Track one frame: ``image`` RGB ``uint8 [H, W, 3]``, ``blobs`` its classified regions."""
        cfg = self.cfg
        self.backfilled = []
        for t in self.tracks:
            t.mean, t.cov = self.ekf.predict(t.mean, t.cov)
            t.mask = None
        pred = np.array([self._predicted_box(t) for t in self.tracks]).reshape(-1, 4)
        boxes = np.array([b.box for b in blobs]).reshape(-1, 4)
        centers = np.array([b.center for b in blobs]).reshape(-1, 2)
        iou = box_iou(pred, boxes)
        base_r = np.eye(2) * cfg.blob_std ** 2
        d2 = np.array([self.ekf.mahalanobis(t.mean, t.cov, centers, base_r) for t in self.tracks]).reshape(len(self.tracks), len(blobs))
        gated = (iou >= cfg.min_iou) | (d2 <= cfg.gate)

        owners: dict[int, list[int]] = {}
        weights: np.ndarray | None = None
        if cfg.association == "jpda":
            weights = self._jpda(d2, gated)
            for i in range(len(self.tracks)):
                j = int(np.argmax(weights[i, 1:])) if blobs else -1
                if j >= 0 and weights[i, 1 + j] > weights[i, 0]:
                    owners.setdefault(j, []).append(i)
        else:
            cost = np.where(gated, 1.0 - iou + 1e-3 * np.minimum(d2 / cfg.gate, 1.0), _INVALID)
            if cost.size:
                rows, cols = linear_sum_assignment(cost)
                for i, j in zip(rows, cols):
                    if cost[i, j] < _INVALID:
                        owners.setdefault(int(j), []).append(int(i))
        taken = {i for ts in owners.values() for i in ts}

        # Merges: a confirmed target without a region, whose prediction lies inside one.
        if len(blobs):
            cover = box_coverage(pred, boxes)
            for i, t in enumerate(self.tracks):
                if i in taken or not t.confirmed:
                    continue
                j = int(np.argmax(cover[i]))
                if cover[i, j] >= cfg.merge_overlap:
                    owners.setdefault(j, []).append(i)
                    taken.add(i)

        # Fragments: a region nobody took, inside the prediction of a target with a region of its own.
        parts: dict[int, list[int]] = {i: [j] for j, ts in owners.items() if len(ts) == 1 for i in ts}
        free = [j for j in range(len(blobs)) if j not in owners]
        if free and parts:
            solo = sorted(parts)
            inside = box_coverage(boxes[free], pred[solo])
            keep_free = []
            for row, j in enumerate(free):
                k = int(np.argmax(inside[row]))
                if inside[row, k] >= cfg.absorb_overlap:
                    parts[solo[k]].append(j)
                else:
                    keep_free.append(j)
            free = keep_free

        for j, ts in owners.items():
            if len(ts) == 1:
                i = ts[0]
                self._observe(self.tracks[i], image, merge_blobs([blobs[k] for k in parts[i]]), pred[i], weights, i, blobs)
            else:
                pieces = split_region(blobs[j].mask, pred[ts])
                for i, piece in zip(ts, pieces):
                    self._observe_shared(self.tracks[i], image, piece, pred[i])

        survivors: list[ClassicTrack] = []
        for i, t in enumerate(self.tracks):
            if i not in taken or t.mask is None:
                t.misses += 1
                t.frames += 1
                if not t.confirmed or t.misses > cfg.keep_alive:
                    continue
            survivors.append(t)
        self.tracks = survivors
        for j in free:
            self.tracks.append(self._start(image, blobs[j]))

        out = [
            TrackedObject(t.track_id, t.class_id, t.hits / t.frames, t.mask, t.box.astype(np.float32))
            for t in self.tracks
            if t.confirmed and t.mask is not None and t.misses == 0
        ]
        return sorted(out, key=lambda o: o.track_id)

    def _jpda(self, d2: np.ndarray, gated: np.ndarray) -> np.ndarray:
        n, m = d2.shape
        likelihood = np.zeros((n, m))
        base_r = np.eye(2) * self.cfg.blob_std ** 2
        for i, t in enumerate(self.tracks):
            _, S, _ = self.ekf.innovation(t.mean, t.cov, base_r)
            norm = 1.0 / (2.0 * np.pi * np.sqrt(max(np.linalg.det(S), 1e-12)))
            likelihood[i] = np.where(gated[i], norm * np.exp(-0.5 * d2[i]), 0.0)
        return jpda_weights(likelihood, self.cfg.detection_probability, self.cfg.clutter_density)

    def _mean_shift(self, t: ClassicTrack, image: np.ndarray, box: np.ndarray) -> None:
        if not self.cfg.mean_shift or t.model is None:
            return
        found = locate(image, t.model, box, self.cfg.mean_shift_std)
        if found is not None:
            t.mean, t.cov = self.ekf.update(t.mean, t.cov, found.center, np.diag(found.std ** 2))

    def _observe(
        self, t: ClassicTrack, image: np.ndarray, blob: Blob, box: np.ndarray, weights: np.ndarray | None, row: int, blobs: list[Blob]
    ) -> None:
        cfg = self.cfg
        r = self._blob_noise(t, blob)
        if weights is not None:
            t.mean, t.cov = self.ekf.update_pda(
                t.mean, t.cov, np.array([b.center for b in blobs]), weights[row, 1:], float(weights[row, 0]), r
            )
        else:
            t.mean, t.cov = self.ekf.update(t.mean, t.cov, blob.center, r)
        self._mean_shift(t, image, box)
        size = np.array([blob.box[2] - blob.box[0], blob.box[3] - blob.box[1]], np.float64)
        t.size = (1.0 - cfg.size_update) * t.size + cfg.size_update * size
        t.area = float(blob.area)
        t.votes[blob.class_id] += 1
        if cfg.mean_shift:
            model = target_model(image, blob.box, blob.mask, cfg.histogram_bins)
            if model is not None:
                t.model = model if t.model is None else (1.0 - cfg.histogram_update) * t.model + cfg.histogram_update * model
        self._hit(t, blob.mask, blob.box)

    def _observe_shared(self, t: ClassicTrack, image: np.ndarray, piece: np.ndarray, box: np.ndarray) -> None:
        # The shared region's centre belongs to no one target: only the colour cue moves it.
        self._mean_shift(t, image, box)
        if piece.any():
            self._hit(t, piece, tight_box(piece))

    def _hit(self, t: ClassicTrack, mask: np.ndarray, box: np.ndarray) -> None:
        t.mask, t.box = mask, np.asarray(box, np.float32)
        t.hits += 1
        t.frames += 1
        t.misses = 0
        if not t.confirmed and t.hits >= self.cfg.n_init:
            t.confirmed = True
            if self.cfg.backfill:
                # Its tentative frames were consecutive (a tentative target is dropped when missed).
                held = len(t.tentative)
                for k, (past_mask, past_box) in enumerate(t.tentative):
                    self.backfilled.append((held - k, TrackedObject(t.track_id, t.class_id, t.hits / t.frames, past_mask, past_box)))
            t.tentative = []
        elif not t.confirmed and self.cfg.backfill:
            t.tentative.append((mask, t.box))

    def _start(self, image: np.ndarray, blob: Blob) -> ClassicTrack:
        mean, cov = self.ekf.initiate(blob.center, self.cfg.blob_std, _VELOCITY_STD)
        model = target_model(image, blob.box, blob.mask, self.cfg.histogram_bins) if self.cfg.mean_shift else None
        t = ClassicTrack(self._next_id, blob, mean, cov, model)
        self._next_id += 1
        t.confirmed = self.cfg.n_init <= 1
        if t.confirmed or not self.cfg.backfill:
            t.tentative = []
        return t


class DelayedFrames:
    """Holds each frame's objects ``lag`` frames so that :attr:`ClassicTracker.backfilled` can still
    join them; with ``lag`` 0 every frame is ready at once.

    :meth:`push` takes a frame's key (anything: an index, a frame), its objects and the tracker's
    backfilled ``(frames_ago, object)`` pairs and returns the frames that are ready, oldest first,
    as ``(key, objects)``; :meth:`flush` returns the rest at the end. A backfilled object keeps
    only the pixels no object of its frame has (outputs stay disjoint) and is dropped if none
    are left.
    """

    def __init__(self, lag: int) -> None:
        self.lag = lag
        self._frames: list[tuple[object, list[TrackedObject]]] = []

    def push(self, key: object, objects: list[TrackedObject], backfilled: list[tuple[int, TrackedObject]]) -> list[tuple[object, list[TrackedObject]]]:
        for ago, obj in backfilled:
            if not 1 <= ago <= len(self._frames):
                continue
            held = self._frames[-ago][1]
            mask = obj.mask
            for other in held:
                mask &= ~other.mask
            if mask.any():
                held.append(TrackedObject(obj.track_id, obj.class_id, obj.score, mask, tight_box(mask)))
                held.sort(key=lambda o: o.track_id)
        self._frames.append((key, objects))
        ready = self._frames[: max(0, len(self._frames) - self.lag)]
        self._frames = self._frames[len(ready):]
        return ready

    def flush(self) -> list[tuple[object, list[TrackedObject]]]:
        ready, self._frames = self._frames, []
        return ready
