"""Tracker configuration: per-class thresholds and global options, loaded from YAML.

Defaults are Track R-CNN's values tuned on KITTI MOTS val (car: confidence 0.85, keep-alive 4;
pedestrian: confidence 0.94, keep-alive 6; masks below 10 px dropped; last embedding kept;
global Hungarian matching; no motion model). ``configs/tracker/default.yaml`` spells them out.

YAML layout (every key optional; unknown keys are errors; a class left out of ``classes`` keeps
its defaults and a warning line on stderr names the file and the class)::

    classes:
      car:        {score_threshold: 0.85, min_mask_area: 10, max_embedding_distance: 1.0, keep_alive: 4,
                   low_score_threshold: 1.0}   # < score_threshold: ByteTrack's second association
      pedestrian: {score_threshold: 0.94, min_mask_area: 10, max_embedding_distance: 1.0, keep_alive: 6,
                   low_score_threshold: 1.0}
    embedding_update: last      # last | ema
    ema_momentum: 0.9           # weight of the track's old vector in the EMA
    matching: global            # global | cascade
    n_init: 1
    kalman: false
    motion_weight: 0.0
    nsa: false
    gating_threshold: 9.4877
    mask_iou_weight: 0.0
    std_weight_position: 0.1
    std_weight_velocity: 0.05
    std_weight_aspect: 0.2
    overlap_priority: score     # score | nearest: who keeps a pixel two output masks claim
    low_score_min_iou: 0.3      # mask IoU gate of the second association
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from segtrack.data.errors import undecodable_byte
from segtrack.data.mots_objects import CAR, CLASS_IDS, CLASS_NAMES, PEDESTRIAN

#: 95 % quantile of the chi-square distribution with 4 degrees of freedom (the measurement
#: space (cx, cy, aspect, h) of the Kalman filter): the gate on the squared Mahalanobis distance.
CHI2_95_4DOF = 9.4877

EMBEDDING_UPDATES = ("last", "ema")
MATCHING_MODES = ("global", "cascade")
OVERLAP_PRIORITIES = ("score", "nearest")


class TrackerConfigError(ValueError):
    """A tracker config value or key is invalid; ``str`` names the file (if any) and the key."""

    def __init__(self, where: str | None, key: str, message: str) -> None:
        self.where = where
        self.key = key
        self.message = message
        prefix = f"{where}: " if where else ""
        super().__init__(f"{prefix}{key}: {message}")


@dataclass
class ClassTrackerConfig:
    """Options applied to one class's detections and tracks."""

    # Detections scoring below this are dropped before matching.
    score_threshold: float = 0.5
    # Detections whose mask has fewer pixels are dropped (also applied after overlap removal).
    min_mask_area: int = 10
    # Largest Euclidean embedding distance at which a detection may continue a track.
    max_embedding_distance: float = 1.0
    # A track unmatched for more than this many consecutive frames is deleted; a gap of up to
    # keep_alive frames keeps the id.
    keep_alive: int = 4
    # ByteTrack's second association: detections scoring in [low_score_threshold, score_threshold)
    # never start a track, but may continue one seen in the previous frame that no confident
    # detection continued (an object fading into an occlusion scores low). 1.0 (or anything at or
    # above score_threshold) turns it off.
    low_score_threshold: float = 1.0


def _default_classes() -> dict[int, ClassTrackerConfig]:
    # The values Track R-CNN tuned on KITTI MOTS val. The embedding distance threshold depends on the trained
    # network's embedding scale, so 1.0 is our starting value, not Track R-CNN's.
    return {
        CAR: ClassTrackerConfig(score_threshold=0.85, min_mask_area=10, max_embedding_distance=1.0, keep_alive=4),
        PEDESTRIAN: ClassTrackerConfig(score_threshold=0.94, min_mask_area=10, max_embedding_distance=1.0, keep_alive=6),
    }


@dataclass
class TrackerConfig:
    """All tracker options. ``classes`` maps class id (1 car, 2 pedestrian) to its options;
    detections of a class not in it are not tracked.

    From YAML or a dict (:meth:`from_yaml`, :meth:`from_dict`) both classes are always tracked:
    a ``classes`` section that leaves one out gives it the defaults and prints a warning line
    naming the file and the class, because a tracker that silently drops a class scores it as
    all misses. Only code can build a config that tracks one class.
    """

    classes: dict[int, ClassTrackerConfig] = field(default_factory=_default_classes)
    # How a matched track's embedding follows the detection: "last" (Track R-CNN) or "ema".
    embedding_update: str = "last"
    # EMA: new = momentum * old + (1 - momentum) * detection.
    ema_momentum: float = 0.9
    # "global": one Hungarian problem per class; "cascade": DeepSORT's cascade by time since update.
    matching: str = "global"
    # Consecutive hits before a track is confirmed (output); 1 = Track R-CNN (confirmed at birth).
    n_init: int = 1
    # Constant-velocity Kalman filter on (cx, cy, aspect, h) with chi-square gating.
    kalman: bool = False
    # lambda in lambda * motion + (1 - lambda) * appearance (both normalised to [0, 1]); needs kalman.
    motion_weight: float = 0.0
    # Noise-scale-adaptive Kalman: measurement noise scaled by (1 - score); needs kalman.
    nsa: bool = False
    # Gate on the squared Mahalanobis distance (chi-square 95 %, 4 dof).
    gating_threshold: float = CHI2_95_4DOF
    # Weight w of the mask-IoU term: cost = (1 - w) * cost + w * (1 - IoU(track's last mask, det)).
    mask_iou_weight: float = 0.0
    # Kalman noise standard deviations relative to the box height (position, velocity) and to
    # the aspect ratio. DeepSORT's 1/20, 1/160 (30 fps, static cameras) gate out 36-51 % of true
    # frame-to-frame pairs of KITTI MOTS val ground truth (10 fps, moving camera); these gate 2-3 %.
    std_weight_position: float = 0.1
    std_weight_velocity: float = 0.05
    std_weight_aspect: float = 0.2
    # Who keeps a pixel that several output masks claim (MOTS masks are disjoint): "score", the
    # higher-scoring detection (Track R-CNN); "nearest", the object whose box reaches lowest in the
    # frame (largest bottom edge y2). On a ground plane seen by a forward camera the lower object
    # is the nearer one and occludes the other, whose visible part is what MOTS annotates; a
    # mask head that fills an occluded object's box then loses the occluder's pixels to it.
    overlap_priority: str = "score"
    # The second association (``low_score_threshold``) only pairs a track with a detection whose
    # mask overlaps the track's last mask by at least this IoU (ByteTrack gates by box IoU).
    low_score_min_iou: float = 0.3

    def __post_init__(self) -> None:
        self.validate()

    def class_config(self, class_id: int) -> ClassTrackerConfig:
        """The options of class ``class_id`` (``KeyError`` naming the tracked classes if absent)."""
        if class_id not in self.classes:
            raise KeyError(f"class {class_id} is not tracked; tracked classes: {sorted(self.classes)}")
        return self.classes[class_id]

    def validate(self, where: str | None = None) -> None:
        """Raise :class:`TrackerConfigError` (naming ``where`` and the key) on a bad value."""

        def fail(key: str, message: str) -> None:
            raise TrackerConfigError(where, key, message)

        if not isinstance(self.classes, dict) or not self.classes:
            fail("classes", "must map at least one class to its options")
        for cid, cc in self.classes.items():
            name = CLASS_NAMES.get(cid, str(cid))
            if cid not in (CAR, PEDESTRIAN):
                fail(f"classes.{name}", "only car (1) and pedestrian (2) can be tracked")
            if not isinstance(cc, ClassTrackerConfig):
                fail(f"classes.{name}", f"expected ClassTrackerConfig, got {type(cc).__name__}")
            _check_number(fail, f"classes.{name}.score_threshold", cc.score_threshold, 0.0, 1.0)
            _check_int(fail, f"classes.{name}.min_mask_area", cc.min_mask_area, 0)
            _check_number(fail, f"classes.{name}.max_embedding_distance", cc.max_embedding_distance, 0.0, math.inf, open_low=True)
            _check_int(fail, f"classes.{name}.keep_alive", cc.keep_alive, 0)
            _check_number(fail, f"classes.{name}.low_score_threshold", cc.low_score_threshold, 0.0, 1.0)
        if self.embedding_update not in EMBEDDING_UPDATES:
            fail("embedding_update", f"expected one of {list(EMBEDDING_UPDATES)}, got {self.embedding_update!r}")
        _check_number(fail, "ema_momentum", self.ema_momentum, 0.0, 1.0)
        if self.matching not in MATCHING_MODES:
            fail("matching", f"expected one of {list(MATCHING_MODES)}, got {self.matching!r}")
        if self.overlap_priority not in OVERLAP_PRIORITIES:
            fail("overlap_priority", f"expected one of {list(OVERLAP_PRIORITIES)}, got {self.overlap_priority!r}")
        _check_int(fail, "n_init", self.n_init, 1)
        for key in ("kalman", "nsa"):
            if not isinstance(getattr(self, key), bool):
                fail(key, f"expected true or false, got {getattr(self, key)!r}")
        _check_number(fail, "motion_weight", self.motion_weight, 0.0, 1.0)
        if self.motion_weight > 0.0 and not self.kalman:
            fail("motion_weight", "a motion term needs kalman: true")
        if self.nsa and not self.kalman:
            fail("nsa", "the NSA measurement noise needs kalman: true")
        _check_number(fail, "gating_threshold", self.gating_threshold, 0.0, math.inf, open_low=True)
        _check_number(fail, "mask_iou_weight", self.mask_iou_weight, 0.0, 1.0)
        _check_number(fail, "low_score_min_iou", self.low_score_min_iou, 0.0, 1.0)
        _check_number(fail, "std_weight_position", self.std_weight_position, 0.0, math.inf, open_low=True)
        _check_number(fail, "std_weight_velocity", self.std_weight_velocity, 0.0, math.inf, open_low=True)
        _check_number(fail, "std_weight_aspect", self.std_weight_aspect, 0.0, math.inf, open_low=True)

    def to_dict(self) -> dict[str, Any]:
        """Plain types only, in the YAML layout (class names as keys); ``from_dict`` inverts it."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            if f.name == "classes":
                out["classes"] = {CLASS_NAMES[cid]: dataclasses.asdict(cc) for cid, cc in sorted(self.classes.items())}
            else:
                out[f.name] = getattr(self, f.name)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str | None = None) -> "TrackerConfig":
        """Build from the YAML layout. Keys left out take their defaults, per class too; a class
        left out of ``classes`` keeps its defaults, with a warning on stderr naming ``where``."""
        if not isinstance(data, Mapping):
            raise TrackerConfigError(where, "<root>", f"expected a mapping of options, got {type(data).__name__}")
        known = {f.name: f for f in dataclasses.fields(cls)}
        kwargs: dict[str, Any] = {}
        for key, value in data.items():
            if key not in known:
                raise TrackerConfigError(where, str(key), f"unknown key; expected one of {sorted(known)}")
            if key == "classes":
                kwargs["classes"] = _with_default_classes(_classes_from_dict(value, where), where)
            else:
                kwargs[key] = _coerce(value, known[key].type, where, str(key))
        try:
            return cls(**kwargs)
        except TrackerConfigError as err:
            # Re-raise with the file name: __post_init__ does not know where the values came from.
            raise TrackerConfigError(where, err.key, err.message) from None

    @classmethod
    def from_yaml(cls, path: str | os.PathLike) -> "TrackerConfig":
        """Load ``path``; errors name the file and the offending key."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: tracker config not found")
        raw = path.read_bytes()
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as err:
            line, what = undecodable_byte(raw, err)
            raise TrackerConfigError(str(path), "<yaml>", f"line {line}: {what}; expected a UTF-8 YAML file") from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as err:
            raise TrackerConfigError(str(path), "<yaml>", f"not valid YAML: {err}") from None
        if data is None:
            data = {}
        return cls.from_dict(data, where=str(path))

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    def with_overrides(self, changes: Mapping[str, Any], where: str | None = None) -> "TrackerConfig":
        """A new config: this one with ``changes`` (the YAML layout) applied on top.

        Nested mappings merge key by key, so ``{"classes": {"pedestrian": {"keep_alive": 9}}}``
        changes one option of one class and keeps the rest; the result is checked as
        :meth:`from_dict` checks a file, errors naming ``where``.
        """
        if not isinstance(changes, Mapping):
            raise TrackerConfigError(where, "<root>", f"expected a mapping of options, got {type(changes).__name__}")
        return TrackerConfig.from_dict(_deep_merge(self.to_dict(), changes), where=where)


def _deep_merge(base: Mapping[str, Any], changes: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` updated by ``changes``, merging nested mappings key by key (per-class options)."""
    out = dict(base)
    for key, value in changes.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def _classes_from_dict(value: Any, where: str | None) -> dict[int, ClassTrackerConfig]:
    if not isinstance(value, Mapping) or not value:
        raise TrackerConfigError(where, "classes", "expected a non-empty mapping such as {car: {...}, pedestrian: {...}}")
    defaults = _default_classes()
    known = {f.name: f for f in dataclasses.fields(ClassTrackerConfig)}
    out: dict[int, ClassTrackerConfig] = {}
    for name, options in value.items():
        if name not in ("car", "pedestrian"):
            raise TrackerConfigError(where, f"classes.{name}", "unknown class; expected car or pedestrian")
        cid = CLASS_IDS[name]
        if options is None:
            options = {}
        if not isinstance(options, Mapping):
            raise TrackerConfigError(where, f"classes.{name}", f"expected a mapping of options, got {type(options).__name__}")
        cc = dataclasses.replace(defaults[cid])
        for key, v in options.items():
            if key not in known:
                raise TrackerConfigError(where, f"classes.{name}.{key}", f"unknown key; expected one of {sorted(known)}")
            setattr(cc, key, _coerce(v, known[key].type, where, f"classes.{name}.{key}"))
        out[cid] = cc
    return out


def _with_default_classes(classes: dict[int, ClassTrackerConfig], where: str | None) -> dict[int, ClassTrackerConfig]:
    """``classes`` plus the defaults of every class it leaves out, each announced on stderr."""
    out = dict(classes)
    for cid, default in _default_classes().items():
        if cid not in out:
            out[cid] = default
            name = CLASS_NAMES[cid]
            print(
                f"warning: {where or 'tracker config'}: classes has no {name} section; {name} is tracked with the "
                f"defaults (score_threshold {default.score_threshold}, keep_alive {default.keep_alive}); "
                f"write `{name}: {{}}` to say so and silence this line",
                file=sys.stderr,
            )
    return dict(sorted(out.items()))


def _coerce(value: Any, type_name: Any, where: str | None, key: str) -> Any:
    """Check a YAML scalar against the field type (given as a string under postponed annotations)."""
    t = type_name if isinstance(type_name, str) else getattr(type_name, "__name__", str(type_name))
    if t == "bool":
        if not isinstance(value, bool):
            raise TrackerConfigError(where, key, f"expected true or false, got {value!r}")
        return value
    if t == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise TrackerConfigError(where, key, f"expected an integer, got {value!r}")
        return value
    if t == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TrackerConfigError(where, key, f"expected a number, got {value!r}")
        return float(value)
    if t == "str":
        if not isinstance(value, str):
            raise TrackerConfigError(where, key, f"expected a string, got {value!r}")
        return value
    return value


def _check_number(fail: Any, key: str, value: Any, low: float, high: float, open_low: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
        fail(key, f"expected a number, got {value!r}")
    if not (value > low if open_low else value >= low) or value > high or math.isinf(value):
        bound = f"({low}, {high}]" if open_low else f"[{low}, {high}]"
        fail(key, f"must be in {bound}, got {value!r}")


def _check_int(fail: Any, key: str, value: Any, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        fail(key, f"expected an integer, got {value!r}")
    if value < low:
        fail(key, f"must be >= {low}, got {value!r}")
