"""Config merging: defaults from configs/env.yaml, overrides checked key by key."""

import pytest

from envs.config import env_config, load_yaml


def test_defaults_resolve():
    cfg = env_config()
    assert cfg == env_config({})
    assert cfg["map"] == "default" and cfg["road"]["lanes"] == 3
    assert cfg["decision_period"] == 1.0 and cfg["dt"] == 0.02


def test_overrides_merge_over_defaults():
    cfg = env_config({"laps": 2, "ego": {"initial_lane": 0}, "traffic": "heavy"})
    assert cfg["laps"] == 2 and cfg["ego"]["initial_lane"] == 0 and cfg["traffic"] == "heavy"
    assert cfg["ego"]["length"] == load_yaml("env.yaml")["ego"]["length"]  # siblings kept


@pytest.mark.parametrize("overrides, key", [
    ({"lapz": 2}, "'lapz'"),
    ({"ego": {"lenght": 5.0}}, "'ego.lenght'"),
    ({"laps": "two"}, "laps"),
    ({"laps": 0}, "laps"),
    ({"dt": -0.02}, "dt"),
    ({"decision_period": 0.03}, "decision_period"),
    ({"latency_ticks": 50}, "latency_ticks"),
    ({"latency_ticks": -1}, "latency_ticks"),
    ({"ego": {"initial_lane": 3}}, "ego.initial_lane"),
    ({"vehicles_count": -5}, "vehicles_count"),
    ({"vehicles_count": 2.5}, "vehicles_count"),
    ({"safety_filter": "yes"}, "safety_filter"),
    ({"road": {"lane_width": 0}}, "road.lane_width"),
    ({"map": ""}, "map"),
    ({"ego": 3}, "ego"),
])
def test_bad_config_names_the_key(overrides, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        env_config(overrides)
