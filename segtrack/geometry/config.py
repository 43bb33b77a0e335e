"""Geometry configuration: camera height, class priors, smoothing, 3D tracking and warnings (YAML).

``configs/geometry/default.yaml`` spells out every value. Every key is optional; an unknown key
or a value of the wrong kind raises :class:`GeometryConfigError` naming the file and the key.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from segtrack.geometry.behaviour import WarningConfig
from segtrack.geometry.distance import ESTIMATORS, ClassPrior
from segtrack.geometry.ground import KITTI_CAMERA_HEIGHT
from segtrack.geometry.smoothing import SmoothingConfig
from segtrack.geometry.track3d import Track3DConfig

CLASSES = ("car", "pedestrian")


class GeometryConfigError(ValueError):
    """A geometry config key or value is invalid; ``str`` names the file (if any) and the key."""

    def __init__(self, where: str | None, key: str, message: str) -> None:
        self.where, self.key = where, key
        super().__init__(f"{where or '<config>'}: {key}: {message}")


def _default_priors() -> dict[str, ClassPrior]:
    return {
        "car": ClassPrior(height=1.5, width=1.6, length=3.9, contact_offset=1.5, top_offset=2.0, height_sigma=0.1, ground_sigma=0.3),
        "pedestrian": ClassPrior(height=1.75, width=0.65, length=0.85, contact_offset=0.0, top_offset=0.0, height_sigma=0.08, ground_sigma=0.3),
    }


@dataclass(frozen=True)
class GeometryConfig:
    camera_height: float = KITTI_CAMERA_HEIGHT
    estimator: str = "fused"
    smooth: bool = True
    classes: dict[str, ClassPrior] = field(default_factory=_default_priors)
    smoothing: SmoothingConfig = field(default_factory=SmoothingConfig)
    tracking: Track3DConfig = field(default_factory=Track3DConfig)
    warnings: WarningConfig = field(default_factory=WarningConfig)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None, where: str | None = None) -> "GeometryConfig":
        data = {} if data is None else data
        if not isinstance(data, Mapping):
            raise GeometryConfigError(where, "<top>", f"expected a mapping of keys, got {type(data).__name__}")
        default = cls()
        known = {f.name for f in dataclasses.fields(cls)}
        for key in data:
            if key not in known:
                raise GeometryConfigError(where, str(key), f"unknown key; expected one of {', '.join(sorted(known))}")
        values: dict[str, Any] = {}
        values["camera_height"] = _number(data.get("camera_height", default.camera_height), where, "camera_height", positive=True)
        estimator = data.get("estimator", default.estimator)
        if estimator not in ESTIMATORS:
            raise GeometryConfigError(where, "estimator", f"expected one of {', '.join(ESTIMATORS)}, got {estimator!r}")
        values["estimator"] = estimator
        smooth = data.get("smooth", default.smooth)
        if not isinstance(smooth, bool):
            raise GeometryConfigError(where, "smooth", f"expected true or false, got {smooth!r}")
        values["smooth"] = smooth
        classes = data.get("classes", {}) or {}
        if not isinstance(classes, Mapping):
            raise GeometryConfigError(where, "classes", "expected a mapping class -> priors")
        priors = dict(default.classes)
        for name, section in classes.items():
            if name not in CLASSES:
                raise GeometryConfigError(where, f"classes.{name}", f"unknown class; expected one of {', '.join(CLASSES)}")
            priors[name] = _section(ClassPrior, section, priors[name], where, f"classes.{name}")
        values["classes"] = priors
        values["smoothing"] = _section(SmoothingConfig, data.get("smoothing"), default.smoothing, where, "smoothing")
        values["tracking"] = _section(Track3DConfig, data.get("tracking"), default.tracking, where, "tracking")
        values["warnings"] = _section(WarningConfig, data.get("warnings"), default.warnings, where, "warnings")
        return cls(**values)

    @classmethod
    def from_yaml(cls, path: str | os.PathLike) -> "GeometryConfig":
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: geometry config not found")
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except UnicodeDecodeError:
            raise GeometryConfigError(str(path), "<yaml>", "not UTF-8 text; expected a YAML file") from None
        except yaml.YAMLError as err:
            raise GeometryConfigError(str(path), "<yaml>", f"not valid YAML: {err}") from None
        return cls.from_dict(data, where=str(path))


def _number(value: Any, where: str | None, key: str, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise GeometryConfigError(where, key, f"expected a finite number, got {value!r}")
    if positive and value <= 0:
        raise GeometryConfigError(where, key, f"expected a positive number, got {value!r}")
    return float(value)


def _section(cls: type, data: Any, default: Any, where: str | None, prefix: str) -> Any:
    """``default`` with the keys of ``data`` replaced, each checked against the field's type."""
    if data is None:
        return default
    if not isinstance(data, Mapping):
        raise GeometryConfigError(where, prefix, f"expected a mapping, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    changes: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}.{key}"
        if key not in fields:
            raise GeometryConfigError(where, name, f"unknown key; expected one of {', '.join(fields)}")
        current = getattr(default, key)
        if isinstance(current, bool):
            if not isinstance(value, bool):
                raise GeometryConfigError(where, name, f"expected true or false, got {value!r}")
        elif isinstance(current, int):
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise GeometryConfigError(where, name, f"expected a non-negative integer, got {value!r}")
        elif isinstance(current, float):
            value = _number(value, where, name)
            if value < 0:
                raise GeometryConfigError(where, name, f"expected a non-negative number, got {value!r}")
        elif isinstance(current, str):
            if not isinstance(value, str):
                raise GeometryConfigError(where, name, f"expected a string, got {value!r}")
        changes[key] = value
    try:
        return dataclasses.replace(default, **changes)
    except ValueError as err:
        raise GeometryConfigError(where, prefix, str(err)) from None
