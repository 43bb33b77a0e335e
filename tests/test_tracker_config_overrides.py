"""TrackerConfig.with_overrides: a config file plus a few changed values (the training module's
``tracker_overrides``), merged per class and checked like a file."""

from __future__ import annotations

from pathlib import Path

import pytest

from segtrack.data import CAR, PEDESTRIAN
from segtrack.tracking import TrackerConfig, TrackerConfigError

CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs" / "tracker"


def test_overrides_merge_per_class_and_keep_the_rest() -> None:
    base = TrackerConfig.from_yaml(CONFIG_DIR / "deepsort.yaml")
    changed = base.with_overrides({"classes": {"pedestrian": {"keep_alive": 9}}, "motion_weight": 0.5})
    assert changed.classes[PEDESTRIAN].keep_alive == 9
    assert changed.classes[PEDESTRIAN].score_threshold == base.classes[PEDESTRIAN].score_threshold == 0.94
    assert changed.classes[CAR] == base.classes[CAR]
    assert (changed.motion_weight, changed.matching, changed.n_init, changed.kalman) == (0.5, "cascade", 3, True)
    # the original is left as it was
    assert base.classes[PEDESTRIAN].keep_alive == 6 and base.motion_weight == 0.2


def test_overrides_round_trip_through_to_dict() -> None:
    base = TrackerConfig()
    assert base.with_overrides({}) == base
    changed = base.with_overrides({"classes": {"car": {"score_threshold": 0.6}}, "overlap_priority": "nearest"})
    assert TrackerConfig.from_dict(changed.to_dict()) == changed
    assert changed.to_dict()["classes"]["car"]["score_threshold"] == 0.6
    assert changed.to_dict()["classes"]["pedestrian"] == base.to_dict()["classes"]["pedestrian"]


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"classes": {"car": {"score_threshold": 1.5}}}, "overrides: classes.car.score_threshold: must be in [0.0, 1.0]"),
        ({"classes": {"bus": {}}}, "overrides: classes.bus: unknown class; expected car or pedestrian"),
        ({"matchin": "global"}, "overrides: matchin: unknown key"),
        ({"motion_weight": 0.3}, "overrides: motion_weight: a motion term needs kalman: true"),
        ({"n_init": "3"}, "overrides: n_init: expected an integer, got '3'"),
    ],
)
def test_bad_overrides_name_where_and_the_key(changes: dict, message: str) -> None:
    with pytest.raises(TrackerConfigError) as err:
        TrackerConfig().with_overrides(changes, where="overrides")
    assert str(err.value).startswith(message), str(err.value)


def test_overrides_must_be_a_mapping() -> None:
    with pytest.raises(TrackerConfigError, match=r"^overrides: <root>: expected a mapping of options, got list$"):
        TrackerConfig().with_overrides([("n_init", 2)], where="overrides")  # type: ignore[arg-type]
