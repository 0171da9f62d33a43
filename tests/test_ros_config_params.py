"""nodes.config_params: config dataclasses <-> dotted ROS parameter names (no ROS needed)."""

from __future__ import annotations

import math

import pytest

from mpc_wall import FollowerConfig
from mpc_wall.nodes.config_params import field_descriptions, flatten, rebuild
from mpc_wall.safety import SafetyConfig


def test_flatten_names_and_defaults():
    specs = {s.name: s for s in flatten(FollowerConfig(), exclude=("vehicle",))}
    for name in ("side", "velocity", "desired_distance", "controller", "pd.kp", "pd.kd", "front_turn.c_v",
                 "perception.min_points", "safety.stopping.time_gain"):
        assert name in specs, name
    assert not any(n.startswith("vehicle.") for n in specs)
    assert specs["pd.kp"].default == 2.0 and isinstance(specs["pd.kp"].default, float)
    assert specs["side"].default == -1 and isinstance(specs["side"].default, int)
    assert specs["perception.min_points"].default == 5
    assert isinstance(specs["front_turn.enabled"].default, bool)


def test_descriptions_carry_the_docstring_with_units():
    specs = {s.name: s for s in flatten(FollowerConfig())}
    assert "[m/s]" in specs["velocity"].description
    assert "[rad/m]" in specs["pd.kp"].description
    assert "[s]" in specs["safety.stopping.time_gain"].description
    d = field_descriptions(SafetyConfig)
    assert "stopping distance" not in d.get("side_distance", "") and "[m]" in d["side_distance"]


def test_rebuild_applies_nested_values_and_keeps_the_rest():
    base = FollowerConfig(controller="pd")
    cfg = rebuild(base, {"velocity": 2, "pd.kp": 3.0, "safety.stopping.time_gain": 0.6, "side": 1})
    assert cfg.velocity == 2.0 and isinstance(cfg.velocity, float)
    assert cfg.pd.kp == 3.0 and cfg.pd.kd == base.pd.kd
    assert cfg.safety.stopping.time_gain == 0.6 and cfg.side == 1
    assert base.velocity == 1.0  # frozen: the base is untouched
    assert rebuild(base, {}) is base


@pytest.mark.parametrize(
    ("values", "match"),
    [
        ({"velocity": -1.0}, "velocity"),
        ({"velocity": math.nan}, "velocity"),
        ({"velocity": 99.0}, "velocity"),
        ({"desired_distance": 0.0}, "desired_distance"),
        ({"side": 0}, "side"),
        ({"controller": "bang_bang"}, "controller"),
        ({"pd.kp": -1.0}, "kp"),
        ({"perception.min_points": 1}, "min_points"),
        ({"safety.stopping.model": "magic"}, "model"),
        ({"no_such": 1.0}, "no field"),
        ({"pd.no_such": 1.0}, "no field"),
        ({"velocity.x": 1.0}, "not a nested config"),
    ],
)
def test_rebuild_rejects_invalid_values_naming_the_field(values, match):
    with pytest.raises(ValueError, match=match):
        rebuild(FollowerConfig(), values)
