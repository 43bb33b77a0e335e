"""Settings of the classic fixed-camera tracker, one dataclass per stage, loaded from YAML.

``configs/classic/default.yaml`` spells out every value with what it is; every key is optional,
an unknown key or a value of the wrong kind is an error naming the file and the key
(``ClassicConfigError``). Sizes in pixels are at the *source* resolution.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

ASSOCIATIONS = ("hungarian", "jpda")


class ClassicConfigError(ValueError):
    """A bad key or value; ``str`` is ``<file>: <key>: <what was expected>``."""

    def __init__(self, where: str | None, key: str, message: str) -> None:
        prefix = f"{where}: " if where else ""
        super().__init__(f"{prefix}{key}: {message}")


@dataclass
class BackgroundConfig:
    """Adaptive mixture-of-Gaussians background (OpenCV's MOG2, Zivkovic's variant of Stauffer-Grimson)."""

    mixtures: int = 6  # Gaussians per pixel (the six of Veeraraghavan and Papanikolopoulos)
    history: int = 500  # frames of OpenCV's default learning rate 1/history (learning_rate < 0)
    var_threshold: float = 9.0  # squared Mahalanobis distance a pixel must exceed to be foreground
    learning_rate: float = 0.005  # per frame; small, so a vehicle that stops stays foreground for a while
    shadows: bool = True  # mark darker, same-colour pixels as shadow and drop them
    shadow_threshold: float = 0.5  # a shadow is at most this much darker than the background
    bootstrap_frames: int = 30  # the first frames' per-pixel median starts the model (0: start from frame 0)
    gain_compensation: bool = True  # divide each frame by its per-channel gain against the background
    realign_fraction: float = 0.15  # a frame with more foreground than this is tested for camera shake
    reset_fraction: float = 0.5  # a frame with more foreground than this restarts the model from it
    max_width: int = 384  # frames wider than this are modelled at a reduced size (speed)


@dataclass
class BlobConfig:
    """Foreground mask -> connected regions."""

    open_size: int = 3  # opening kernel (removes speckle), pixels at the modelled size; 0 = none
    close_size: int = 5  # closing kernel (fills holes), pixels at the modelled size; 0 = none
    min_area: int = 80  # smaller regions are dropped (source pixels); tuned on train (40 before the split)


@dataclass
class SplitConfig:
    """A region whose pixels move in two ways is cut in two (see ``segtrack.classic.motion``)."""

    enabled: bool = True  # dense optical flow each frame, and the motion split of large regions
    min_region_area: int = 200  # smaller regions are never split (source pixels)
    min_speed_difference: float = 1.0  # pixels / frame (source size) between the two groups' mean motions
    min_share: float = 0.2  # each group holds at least this share of the region
    min_separation: float = 4.5  # distance of the two groups' mean motions over their pooled std
    min_area: int = 40  # a part's connected piece smaller than this joins the nearest part (source pixels)
    max_parts: int = 3  # at most this many parts per region
    keep_pedestrians: bool = False  # true: a region classified a pedestrian is not tried (legs and body move two ways)
    flow_scale: int = 1  # finest pyramid level of the optical flow: 0 full size (slow), 1 half, 2 quarter


@dataclass
class ColourSplitConfig:
    """A region of two side-by-side colours is cut in two (see ``segtrack.classic.colour``).

    Off by default: on held-out procedural sequences it moved car sMOTSA by +0.8 to +1.1 and
    pedestrian sMOTSA by -1.3 to -1.4 (within the spread of those clips) at 0.79x the speed.
    It is for scenes where differently painted vehicles queue or park side by side, which the
    motion split cannot cut. The values below are those ``segtrack tune --method classic``
    chose on 48 training sequences with it on.
    """

    enabled: bool = False  # try every large region after the motion split
    min_region_area: int = 200  # smaller regions are never split (source pixels)
    min_chroma: float = 12.0  # CIELAB chroma a pixel needs to vote (glass, tyres, shadows, grey paint do not)
    min_colour_distance: float = 60.0  # CIELAB (a, b) distance between the two groups' mean colours
    min_separation: float = 4.5  # that distance over the groups' pooled std (one car's body, windows and shading: 2.6-3.6)
    min_share: float = 0.2  # each group holds at least this share of the region's coloured pixels
    max_column_overlap_car: float = 1.0  # region classified a car: the groups' column ranges may overlap this share of the narrower one
    max_column_overlap_pedestrian: float = 0.3  # region classified a pedestrian (shirt and trousers are stacked): side by side only
    min_area: int = 40  # a group's largest piece needs this many source pixels to be a part
    max_parts: int = 3  # at most this many parts per region


@dataclass
class ClassifyConfig:
    """Car vs pedestrian from the region's oriented box (see ``segtrack.classic.classify``)."""

    pedestrian_max_area: float = 0.03  # share of the frame; larger regions are cars
    pedestrian_min_elongation: float = 1.6  # long side / short side of the oriented box
    pedestrian_max_tilt: float = 30.0  # degrees between the long side and the image vertical


@dataclass
class TrackerSettings:
    """Association, filter and track life cycle."""

    association: str = "jpda"  # jpda | hungarian
    mean_shift: bool = True  # a colour-histogram mean-shift measurement beside the blob's
    n_init: int = 3  # consecutive matched frames before a track is output (train: 3 with backfill, 2 without)
    backfill: bool = True  # once confirmed, also output a track's n_init - 1 tentative frames (output lags n_init - 1 frames)
    keep_alive: int = 5  # frames a confirmed track may go unmatched and keep its id
    min_iou: float = 0.1  # smallest box IoU of a prediction and a region that may match
    gate: float = 9.21  # squared Mahalanobis gate on the centre (chi-square 99 %, 2 dof)
    merge_overlap: float = 0.3  # share of an unmatched track's predicted box inside another's region: merged
    absorb_overlap: float = 0.7  # share of a stray region inside a track's predicted box: a fragment of it
    acceleration_std: float = 1.0  # process noise, pixels / frame^2
    blob_std: float = 1.5  # centre noise of a region, pixels, before its area change is added
    area_change_std: float = 20.0  # pixels of noise per unit relative area change (the paper's measurement noise)
    mean_shift_std: float = 3.0  # floor of the mean-shift centre noise, pixels
    histogram_bins: int = 8  # per RGB channel
    histogram_update: float = 0.1  # weight of a new appearance in the colour model
    size_update: float = 0.5  # weight of a new region size in the track's box size
    detection_probability: float = 0.9  # JPDA: P_D
    clutter_density: float = 1e-4  # JPDA: false regions per pixel (lambda)


@dataclass
class ClassicConfig:
    background: BackgroundConfig = field(default_factory=BackgroundConfig)
    blobs: BlobConfig = field(default_factory=BlobConfig)
    split: SplitConfig = field(default_factory=SplitConfig)
    colour_split: ColourSplitConfig = field(default_factory=ColourSplitConfig)
    classify: ClassifyConfig = field(default_factory=ClassifyConfig)
    tracker: TrackerSettings = field(default_factory=TrackerSettings)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None, where: str | None = None) -> "ClassicConfig":
        data = {} if data is None else data
        if not isinstance(data, Mapping):
            raise ClassicConfigError(where, "(top level)", f"expected a mapping of sections, got {type(data).__name__}")
        sections = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - set(sections))
        if unknown:
            raise ClassicConfigError(where, str(unknown[0]), f"unknown section; known: {sorted(sections)}")
        kwargs = {}
        for name, f in sections.items():
            kind = f.default_factory  # type: ignore[misc]
            kwargs[name] = _section(kind, data.get(name), name, where)
        cfg = cls(**kwargs)
        cfg.validate(where)
        return cfg

    @classmethod
    def from_yaml(cls, path: str | os.PathLike) -> "ClassicConfig":
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise FileNotFoundError(f"{p}: classic tracker config not found") from None
        except UnicodeDecodeError as err:
            raise ClassicConfigError(str(p), "(file)", f"not UTF-8 text (byte offset {err.start})") from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as err:
            mark = getattr(err, "problem_mark", None)
            line = f"line {mark.line + 1}" if mark is not None else "(file)"
            raise ClassicConfigError(str(p), line, f"not valid YAML: {getattr(err, 'problem', err)}") from None
        return cls.from_dict(data, str(p))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def validate(self, where: str | None = None) -> None:
        b, bl, c, t, sp = self.background, self.blobs, self.classify, self.tracker, self.split

        def need(ok: bool, key: str, what: str, value: Any) -> None:
            if not ok:
                raise ClassicConfigError(where, key, f"expected {what}, got {value!r}")

        need(1 <= b.mixtures <= 10, "background.mixtures", "an integer 1..10", b.mixtures)
        need(b.history >= 1, "background.history", "an integer >= 1", b.history)
        need(b.var_threshold > 0, "background.var_threshold", "a positive number", b.var_threshold)
        need(b.learning_rate < 0 or b.learning_rate <= 1, "background.learning_rate", "0..1, or < 0 for 1/history", b.learning_rate)
        need(0 < b.shadow_threshold < 1, "background.shadow_threshold", "a number in (0, 1)", b.shadow_threshold)
        need(b.bootstrap_frames >= 0, "background.bootstrap_frames", "an integer >= 0", b.bootstrap_frames)
        need(0 < b.reset_fraction <= 1, "background.reset_fraction", "a number in (0, 1]", b.reset_fraction)
        need(0 < b.realign_fraction <= 1, "background.realign_fraction", "a number in (0, 1]", b.realign_fraction)
        need(b.max_width >= 16, "background.max_width", "an integer >= 16", b.max_width)
        need(bl.open_size >= 0 and bl.close_size >= 0, "blobs.open_size/close_size", "integers >= 0", (bl.open_size, bl.close_size))
        need(bl.min_area >= 1, "blobs.min_area", "an integer >= 1", bl.min_area)
        need(sp.min_region_area >= 1, "split.min_region_area", "an integer >= 1", sp.min_region_area)
        need(sp.min_speed_difference > 0 and math.isfinite(sp.min_speed_difference), "split.min_speed_difference",
             "a positive number", sp.min_speed_difference)
        need(sp.min_separation >= 0 and math.isfinite(sp.min_separation), "split.min_separation", "a number >= 0",
             sp.min_separation)
        need(0 < sp.min_share <= 0.5, "split.min_share", "a number in (0, 0.5]", sp.min_share)
        need(sp.min_area >= 1, "split.min_area", "an integer >= 1", sp.min_area)
        need(0 <= sp.flow_scale <= 4, "split.flow_scale", "an integer 0..4", sp.flow_scale)
        need(sp.max_parts >= 2, "split.max_parts", "an integer >= 2", sp.max_parts)
        cs = self.colour_split
        need(cs.min_region_area >= 1, "colour_split.min_region_area", "an integer >= 1", cs.min_region_area)
        for key in ("min_chroma", "min_colour_distance", "min_separation"):
            value = getattr(cs, key)
            need(value >= 0 and math.isfinite(value), f"colour_split.{key}", "a number >= 0", value)
        need(0 < cs.min_share <= 0.5, "colour_split.min_share", "a number in (0, 0.5]", cs.min_share)
        for key in ("max_column_overlap_car", "max_column_overlap_pedestrian"):
            value = getattr(cs, key)
            need(0 <= value <= 1, f"colour_split.{key}", "a number in [0, 1]", value)
        need(cs.min_area >= 1, "colour_split.min_area", "an integer >= 1", cs.min_area)
        need(cs.max_parts >= 2, "colour_split.max_parts", "an integer >= 2", cs.max_parts)
        need(0 < c.pedestrian_max_area <= 1, "classify.pedestrian_max_area", "a share of the frame in (0, 1]", c.pedestrian_max_area)
        need(c.pedestrian_min_elongation >= 1, "classify.pedestrian_min_elongation", "a number >= 1", c.pedestrian_min_elongation)
        need(0 <= c.pedestrian_max_tilt <= 90, "classify.pedestrian_max_tilt", "degrees 0..90", c.pedestrian_max_tilt)
        need(t.association in ASSOCIATIONS, "tracker.association", f"one of {list(ASSOCIATIONS)}", t.association)
        need(t.n_init >= 1, "tracker.n_init", "an integer >= 1", t.n_init)
        need(t.keep_alive >= 0, "tracker.keep_alive", "an integer >= 0", t.keep_alive)
        for key in ("min_iou", "merge_overlap", "absorb_overlap", "histogram_update", "size_update"):
            value = getattr(t, key)
            need(0 <= value <= 1, f"tracker.{key}", "a number in [0, 1]", value)
        for key in ("gate", "acceleration_std", "blob_std", "mean_shift_std", "clutter_density"):
            value = getattr(t, key)
            need(value > 0 and math.isfinite(value), f"tracker.{key}", "a positive number", value)
        need(t.area_change_std >= 0, "tracker.area_change_std", "a number >= 0", t.area_change_std)
        need(2 <= t.histogram_bins <= 64, "tracker.histogram_bins", "an integer 2..64", t.histogram_bins)
        need(0 < t.detection_probability < 1, "tracker.detection_probability", "a number in (0, 1)", t.detection_probability)


def _section(kind: type, data: Any, name: str, where: str | None) -> Any:
    if data is None:
        return kind()
    if not isinstance(data, Mapping):
        raise ClassicConfigError(where, name, f"expected a mapping, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(kind)}
    values = {}
    for key, value in data.items():
        if key not in fields:
            raise ClassicConfigError(where, f"{name}.{key}", f"unknown key; known: {sorted(fields)}")
        default = getattr(kind(), key)
        values[key] = _typed(value, default, f"{name}.{key}", where)
    return kind(**values)


def _typed(value: Any, default: Any, key: str, where: str | None) -> Any:
    """``value`` as the type of ``default`` (bool, int, float or str), else an error naming ``key``."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ClassicConfigError(where, key, f"expected true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ClassicConfigError(where, key, f"expected an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ClassicConfigError(where, key, f"expected a number, got {value!r}")
        return float(value)
    if not isinstance(value, str):
        raise ClassicConfigError(where, key, f"expected a string, got {value!r}")
    return value
