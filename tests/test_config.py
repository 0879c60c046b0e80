"""The env's and the traffic's config: configs/env.yaml and configs/traffic.yaml merged with overrides,
every key checked against ENV_SCHEMA and TRAFFIC_SCHEMA."""

import copy
import math
import pathlib
import re

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers HighwayLoop-v0)
from envs.config import ENV_SCHEMA, ConfigError, env_config, load_yaml, schema_gaps
from envs.sim.traffic_config import TRAFFIC_SCHEMA, resolve_traffic_config, traffic_settings
from envs.units import MPH

LOOP = 6946.0  # m, the default loop


def leaf_keys(tree, prefix=""):
    out = []
    for key, value in tree.items():
        if isinstance(value, dict):
            out += leaf_keys(value, f"{prefix}{key}.")
        else:
            out.append(f"{prefix}{key}")
    return out


def plain_merge(defaults, overrides):
    """The merge written the obvious way, to compare the resolver's values with."""
    out = copy.deepcopy(defaults)
    for key, value in overrides.items():
        out[key] = plain_merge(out[key], value) if isinstance(out[key], dict) else value
    return out


def drive(config, steps=4, seed=0):
    """Distance the ego covers in ``steps`` ACC decisions."""
    env = gym.make("HighwayLoop-v0", config=config)
    env.reset(seed=seed)
    start = env.unwrapped.world.progress
    for _ in range(steps):
        env.step(0)
    distance = env.unwrapped.world.progress - start
    env.close()
    return distance


def test_defaults_resolve():
    cfg = env_config()
    assert cfg == env_config({}) == load_yaml("env.yaml")
    assert cfg["map"] == "default" and cfg["road"]["lanes"] == 3
    assert cfg["decision_period"] == 1.0 and cfg["dt"] == 0.02


@pytest.mark.parametrize("name, schema", [("env.yaml", ENV_SCHEMA), ("traffic.yaml", TRAFFIC_SCHEMA)])
def test_every_yaml_key_has_its_own_spec_and_every_spec_a_key(name, schema):
    assert schema_gaps(load_yaml(name), schema) == ([], [])


def test_overrides_merge_over_defaults():
    cfg = env_config({"laps": 2, "ego": {"initial_lane": 0}, "traffic": "heavy"})
    assert cfg["laps"] == 2 and cfg["ego"]["initial_lane"] == 0 and cfg["traffic"] == "heavy"
    assert cfg["ego"]["length"] == load_yaml("env.yaml")["ego"]["length"]  # siblings kept


GOOD = [
    {"traffic": "heavy", "laps": 1},
    {"ego": {"initial_lane": 0, "initial_speed": 10}},
    {"road": {"speed_limit_mph": 60}, "time_limit": 100},
    {"observation": {"type": "kinematics"}, "record_trace": True},
    {"executor": {"change_times": [2.0, 3.0], "weights": {"jerk": 0.1}}, "safety": {"tiv_min": 0.6}},
    {"traffic": {"preset": "light", "density": 5.0}, "vehicles_count": 7},
    {"reward": {"collision": -5}, "latency_ticks": 0, "decision_period": 0.5},
    {"map": "default", "safety_filter": False, "limits": {"road_d_min": 1.0}},
]


@pytest.mark.parametrize("overrides", GOOD)
def test_good_configs_resolve_to_the_merged_values(overrides):
    cfg = env_config(overrides)
    assert cfg == plain_merge(load_yaml("env.yaml"), overrides)
    for key in leaf_keys(load_yaml("env.yaml")):  # numbers come back as floats where the YAML has floats
        value, default = cfg, load_yaml("env.yaml")
        for part in key.split("."):
            value, default = value[part], default[part]
        if isinstance(default, float):
            assert type(value) is float, key


def test_the_result_shares_nothing_with_the_overrides():
    overrides = {"executor": {"change_times": [2.0, 3.0]}, "traffic": {"drivers": {"length": [4.0, 4.5]}}}
    cfg = env_config(overrides)
    cfg["executor"]["change_times"].append(9.0)
    cfg["traffic"]["drivers"]["length"][0] = 1.0
    assert overrides == {"executor": {"change_times": [2.0, 3.0]}, "traffic": {"drivers": {"length": [4.0, 4.5]}}}


def test_numpy_scalars_and_paths_count_as_python_values():
    cfg = env_config({"road": {"lanes": np.int64(4), "lane_width": np.float32(3.5)}, "laps": np.int32(2),
                      "safety_filter": np.bool_(False), "dt": np.float64(0.02), "vehicles_count": np.uint8(9),
                      "executor": {"speed_offsets": np.array([0.0, -1.0]), "change_times": (2.5, 3.0)},
                      "observation": {"type": np.str_("kinematics")}, "map": pathlib.Path("maps/x.csv")})
    assert type(cfg["road"]["lanes"]) is int and type(cfg["laps"]) is int and type(cfg["vehicles_count"]) is int
    assert cfg["safety_filter"] is False and type(cfg["dt"]) is float and cfg["road"]["lane_width"] == 3.5
    assert cfg["executor"]["speed_offsets"] == [0.0, -1.0] and cfg["executor"]["change_times"] == [2.5, 3.0]
    assert cfg["map"] == str(pathlib.Path("maps/x.csv")) and type(cfg["observation"]["type"]) is str


@pytest.mark.parametrize("overrides, key", [
    ({"lapz": 2}, "unknown key 'lapz'; known keys here: decision_period, dt"),
    ({"ego": {"lenght": 5.0}}, "unknown key 'ego.lenght'; known keys here: clear_zone_ahead"),
    ({"laps": "two"}, "laps: must be an integer >= 1"),
    ({"laps": 0}, "laps: must be an integer >= 1, got 0"),
    ({"laps": 2.0}, "laps: must be an integer"),
    ({"laps": np.float64(2.0)}, "laps: must be an integer"),
    ({"dt": -0.02}, "dt: must be a finite number > 0"),
    ({"dt": math.inf}, "dt: must be a finite number > 0, got inf"),
    ({"dt": math.nan}, "dt: must be a finite number"),
    ({"decision_period": 0.03}, "decision_period: must be a positive multiple of dt=0.02"),
    ({"latency_ticks": 50}, "latency_ticks: must be an integer in [0, 50)"),
    ({"latency_ticks": -1}, "latency_ticks: must be an integer >= 0"),
    ({"time_limit": math.inf}, "time_limit: must be a finite number > 0"),
    ({"ego": {"initial_lane": 3}}, "ego.initial_lane: must be an integer >= 0 and < 3 (road.lanes)"),
    ({"ego": {"initial_lane": True}}, "ego.initial_lane: must be an integer"),
    ({"ego": {"initial_speed": 23.0}}, "ego.initial_speed: must be a finite number >= 0 and <= 22.102"),
    ({"ego": {"initial_s": math.nan}}, "ego.initial_s: must be a finite number, got nan"),
    ({"ego": {"initial_s": math.inf}}, "ego.initial_s: must be a finite number, got inf"),
    ({"ego": {"width": 4.5}}, "ego.width: must be a finite number > 0 and < 4 (road.lane_width)"),
    ({"vehicles_count": -5}, "vehicles_count: must be null or an integer >= 0"),
    ({"vehicles_count": 2.5}, "vehicles_count: must be null or an integer"),
    ({"safety_filter": "yes"}, "safety_filter: must be true or false"),
    ({"safety_filter": 1}, "safety_filter: must be true or false"),
    ({"road": {"lane_width": 0}}, "road.lane_width: must be a finite number > 0"),
    ({"road": {"lanes": 1}}, "road.lanes: must be an integer >= 2"),
    ({"road": {"speed_limit_mph": 500}}, "road.speed_limit_mph: must be a finite number in (0, 100]"),
    ({"road": {"reference_step": 1e-3}}, "road.reference_step: must be a finite number in [0.1, 10]"),
    ({"map": ""}, "map: must be a non-empty file path"),
    ({"map": 3}, "map: must be a non-empty file path"),
    ({"ego": 3}, "ego: must be a mapping (keys: clear_zone_ahead"),
    ({"traffic": "hevy"}, "traffic: unknown preset 'hevy'; choose light, medium, heavy"),
    ({"traffic": 42}, "traffic: must be a preset name (light, medium, heavy) or a dict"),
    ({"traffic": {"idm": {"delta": math.nan}}}, "traffic.idm.delta: must be a finite number > 0"),
    ({"observation": {"type": "pixels"}}, "observation.type: must be one of 'scene', 'kinematics'"),
    ({"observation": {"flow_cars": 0}}, "observation.flow_cars: must be an integer >= 1"),
    ({"observation": {"max_ttc": math.inf}}, "observation.max_ttc: must be a finite number > 0"),
    # reward: finite, or every step pays nan (inf * False)
    ({"reward": {"collision": math.nan}}, "reward.collision: must be a finite number, got nan"),
    ({"reward": {"progress": math.inf}}, "reward.progress: must be a finite number, got inf"),
    ({"reward": {"override": "-0.05"}}, "reward.override: must be a finite number"),
    # safety: validated like every other section
    ({"safety": {"tiv_min": math.nan}}, "safety.tiv_min: must be a finite number >= 0, got nan"),
    ({"safety": {"margin_s": -10}}, "safety.margin_s: must be a finite number >= 0, got -10"),
    ({"safety": {"margin_d": -0.1}}, "safety.margin_d: must be a finite number >= 0"),
    ({"safety": {"ttc_min": math.inf}}, "safety.ttc_min: must be a finite number >= 0"),
    ({"safety": {"min_gap": -1}}, "safety.min_gap: must be a finite number >= 0"),
    ({"safety": {"range": -1}}, "safety.range: must be a finite number > 0, got -1"),
    ({"safety": {"sample_period": 0}}, "safety.sample_period: must be a finite number > 0, got 0"),
    ({"safety": {"sample_period": 5.0}}, "safety.sample_period: must be a finite number > 0 and <= 4 (executor.horizon)"),
    # executor
    ({"executor": {"weights": {"jerk": math.nan}}}, "executor.weights.jerk: must be a finite number >= 0, got nan"),
    ({"executor": {"weights": {"speed": -1.0}}}, "executor.weights.speed: must be a finite number >= 0"),
    ({"executor": {"weights": {"sped": 1.0}}}, "unknown key 'executor.weights.sped'"),
    ({"executor": {"speed_margin": -5}}, "executor.speed_margin: must be a finite number >= 0"),
    ({"executor": {"speed_margin": 30.0}}, "executor.speed_margin: must be a finite number >= 0 and < 22.352"),
    ({"executor": {"follow_headway": -1}}, "executor.follow_headway: must be a finite number >= 0, got -1"),
    ({"executor": {"follow_min_gap": math.nan}}, "executor.follow_min_gap: must be a finite number >= 0"),
    ({"executor": {"replan_period": math.inf}}, "executor.replan_period: must be a finite number > 0, got inf"),
    ({"executor": {"replan_period": 0.0}}, "executor.replan_period: must be a finite number > 0"),
    ({"executor": {"change_times": []}}, "executor.change_times: must be a non-empty list of finite numbers, each > 0, got []"),
    ({"executor": {"change_times": "2.5"}}, "executor.change_times: must be a non-empty list"),
    ({"executor": {"keep_times": [1.0, -2.0]}}, "executor.keep_times: must be a non-empty list of finite numbers, each > 0"),
    ({"executor": {"speed_offsets": [0.0, math.nan]}}, "executor.speed_offsets: must be a non-empty list of finite numbers"),
    ({"executor": {"emergency_times": [0.0]}}, "executor.emergency_times: must be a non-empty list of finite numbers, each > 0"),
    ({"executor": {"horizon": 0.5}}, "executor.horizon: must cover the longest lane change"),
    ({"executor": {"lane_done": 2.5}}, "executor.lane_done: must be a finite number > 0 and < 2 (half a lane"),
    ({"executor": {"straddle_margin": 3.0}}, "executor.straddle_margin: must be a finite number >= 0 and < 3 (limits.straddle_time)"),
    ({"executor": {"smoothed_margin": -0.5}}, "executor.smoothed_margin: must be a finite number >= 0"),
    # limits
    ({"limits": {"road_d_min": 3.0}}, "limits.road_d_min: must be a finite number >= 0 and < 2 (the centre of lane 0"),
    ({"limits": {"road_d_max": 13.0}}, "limits.road_d_max: must be a finite number > 10 (the centre of the outer lane"),
    ({"road": {"lanes": 10}, "limits": {"road_d_max": 11.2}}, "limits.road_d_max: must be a finite number > 38"),
    ({"limits": {"straddle_time": 0}}, "limits.straddle_time: must be a finite number > 0"),
    ({"limits": {"follower_hard_brake": math.inf}}, "limits.follower_hard_brake: must be a finite number > 0"),
    ({"limits": {"smoothed_jerk": 0.4}}, "limits.smoothed_jerk: must be a finite number > 0.5 (executor.smoothed_margin)"),
])
def test_bad_config_names_the_key_and_what_it_allows(overrides, key):
    with pytest.raises(ConfigError) as err:
        env_config(overrides)
    assert str(err.value).startswith(key), str(err.value)
    assert isinstance(err.value, ValueError)


def test_a_bad_dt_is_reported_as_dt():
    """The ticks per decision period derive from dt: a bad dt is the dt's error, not theirs."""
    for dt in (math.inf, -1.0, 0.0, "0.02"):
        with pytest.raises(ConfigError, match=r"^dt: "):
            env_config({"dt": dt})


def test_a_top_level_that_is_not_a_mapping_is_refused():
    with pytest.raises(ConfigError, match=r"^config: must be a mapping"):
        env_config(5)


# --- derived defaults ----------------------------------------------------------------------------

def test_the_time_limit_scales_with_the_laps_unless_set():
    per_lap = load_yaml("env.yaml")["time_limit"]
    assert env_config({"laps": 3})["time_limit"] == 3 * per_lap
    assert env_config({"laps": 3, "time_limit": 100.0})["time_limit"] == 100.0
    assert env_config({"laps": 1})["time_limit"] == per_lap


@pytest.mark.parametrize("lanes, lane_width", [(2, 4.0), (3, 4.0), (4, 3.5), (10, 4.0)])
def test_road_d_max_follows_the_road_width_unless_set(lanes, lane_width):
    cfg = env_config({"road": {"lanes": lanes, "lane_width": lane_width}})
    width = lanes * lane_width
    base = load_yaml("env.yaml")
    margin = base["road"]["lanes"] * base["road"]["lane_width"] - base["limits"]["road_d_max"]
    assert cfg["limits"]["road_d_max"] == pytest.approx(width - margin)
    assert width - 0.5 * lane_width < cfg["limits"]["road_d_max"] <= width
    assert env_config({"road": {"lanes": lanes}, "limits": {"road_d_max": lanes * 4.0 - 1.0}}
                      )["limits"]["road_d_max"] == lanes * 4.0 - 1.0


def test_a_ten_lane_road_keeps_every_lane_on_the_road():
    """With road_d_max derived, the outer lane is drivable: the ego gets there and stays on the road."""
    env = gym.make("HighwayLoop-v0", config={"road": {"lanes": 10}, "ego": {"initial_lane": 8},
                                             "traffic": {"density": 0.0}})
    env.reset(seed=0)
    for _ in range(8):
        _, _, terminated, _, info = env.step(4)  # LANE_CHANGE_RIGHT (outwards) until there is none
        assert not terminated
    base = env.unwrapped
    assert base.road.lane_of(base.world.d) == 9 and not base.executor.in_manoeuvre
    masks = base.action_masks()
    assert masks[3] and not masks[4]  # left offered, no lane further right
    env.close()


# --- the ego must be able to start: limits against the executor's gentlest start ------------------

def start_thresholds(cfg):
    """(accel, jerk) peaks of the executor's gentlest start from rest, from the config's numbers."""
    ex = cfg["executor"]
    cap = cfg["road"]["speed_limit_mph"] * MPH - ex["speed_margin"]
    dv, T = min(max(cap + min(ex["speed_offsets"]), 0.0), cap), max(ex["longitudinal_times"])
    return 1.5 * dv / T, 6.0 * dv / T ** 2


@pytest.mark.parametrize("key, index", [("max_accel", 0), ("max_jerk", 1)])
def test_limits_too_low_to_start_from_rest_are_refused_and_just_enough_drives(key, index):
    need = start_thresholds(env_config())[index]
    with pytest.raises(ConfigError, match=rf"^limits\.{key}: .*start from rest"):
        env_config({"limits": {key: 0.97 * need}})
    assert drive({"limits": {key: 1.03 * need}, "traffic": "light"}) > 10.0


def test_a_speed_limit_the_limits_cannot_reach_is_refused_with_the_reason():
    assert drive({"road": {"speed_limit_mph": 84.0}, "traffic": "light"}) > 20.0
    with pytest.raises(ConfigError, match=r"^limits\.smoothed_accel: .*Δv = .*road\.speed_limit_mph"):
        env_config({"road": {"speed_limit_mph": 85.0}})
    assert drive({"road": {"speed_limit_mph": 85.0}, "limits": {"smoothed_accel": 10.5}, "traffic": "light"}) > 20.0


def test_the_fastest_initial_speed_accepted_drives():
    cfg = env_config()
    cap = cfg["road"]["speed_limit_mph"] * MPH - cfg["executor"]["speed_margin"]
    assert drive({"ego": {"initial_speed": cap}, "traffic": "light"}, steps=3) > 3 * 0.9 * cap
    with pytest.raises(ConfigError, match=r"^ego\.initial_speed: "):
        env_config({"ego": {"initial_speed": cap + 0.01}})


# --- the traffic's config (configs/traffic.yaml) ---------------------------------------------------

@pytest.mark.parametrize("traffic", ["light", "medium", "heavy"])
def test_a_preset_sets_the_density_and_the_count(traffic):
    defaults = load_yaml("traffic.yaml")
    cfg = resolve_traffic_config(traffic, None, LOOP, 3)
    density = defaults["presets"][traffic]["density"]
    assert cfg["density"] == density
    assert cfg["vehicles_count"] == int(round(density * 3 * LOOP / 1000.0))
    rest = {k: v for k, v in cfg.items() if k not in ("preset", "density", "vehicles_count")}
    assert rest == {k: v for k, v in defaults.items() if k not in ("preset", "density")}


@pytest.mark.parametrize("overrides", [
    {"density": 3},
    {"preset": "light", "drivers": {"length": [4.0, 4.5]}},
    {"mobil": {"threshold": -1, "duration": [2, 3]}, "idm": {"max_decel": 9}},
    {"placement": {"jitter": 0.0}, "drivers": {"assertive_share": 1}},
])
def test_overrides_resolve_to_the_merged_values(overrides):
    cfg = traffic_settings(overrides)
    expected = plain_merge(load_yaml("traffic.yaml"), overrides)
    if expected["density"] is None:
        expected["density"] = expected["presets"][expected["preset"]]["density"]
    assert cfg == expected


def test_numpy_values_are_accepted():
    cfg = resolve_traffic_config({"density": np.float64(5.0), "mobil": {"duration": np.array([2.0, 3.0])}},
                                 np.int64(12), np.float64(LOOP), np.int64(3))
    assert cfg["vehicles_count"] == 12 and type(cfg["vehicles_count"]) is int
    assert cfg["mobil"]["duration"] == [2.0, 3.0] and type(cfg["density"]) is float


@pytest.mark.parametrize("traffic, message", [
    ("hevy", "traffic: unknown preset 'hevy'; choose light, medium, heavy"),
    (42, "traffic: must be a preset name (light, medium, heavy) or a dict"),
    ({"preset": "hevy"}, "traffic.preset: unknown preset 'hevy'; choose light, medium, heavy"),
    ({"preset": None}, "traffic.density: set a density or name a preset"),
    ({"density": math.nan}, "traffic.density: must be null or a finite number >= 0, got nan"),
    ({"density": -3.0}, "traffic.density: must be null or a finite number >= 0"),
    ({"presets": {"heavy": {"density": math.inf}}}, "traffic.presets.heavy.density: must be a finite number >= 0"),
    ({"presets": {"jam": {"density": 50.0}}}, "unknown key 'traffic.presets.jam'"),
    ({"drivers": {"time_headway": [2.0, 1.0]}}, "traffic.drivers.time_headway: must be [low, high]"),
    ({"drivers": {"min_gap": [0.0, 1.0]}}, "traffic.drivers.min_gap: must be [low, high]: two finite numbers with low <= high, each > 0"),
    ({"drivers": {"politeness": [0.2, 1.5]}}, "traffic.drivers.politeness: must be [low, high]: two finite numbers with low <= high, each in [0, 1]"),
    ({"drivers": {"length": [4.0, math.nan]}}, "traffic.drivers.length: must be [low, high]"),
    ({"drivers": {"assertive_share": 1.5}}, "traffic.drivers.assertive_share: must be a finite number in [0, 1]"),
    ({"drivers": {"assertive": {"time_headway": [0.0, 1.0]}}}, "traffic.drivers.assertive.time_headway: must be [low, high]"),
    ({"idm": {"delta": "four"}}, "traffic.idm.delta: must be a finite number > 0, got 'four'"),
    ({"idm": {"max_decel": 2.0}}, "traffic.idm.max_decel: must be a finite number >= 2.5 (the top of traffic.drivers.comfort_decel)"),
    ({"mobil": {"threshold": math.inf}}, "traffic.mobil.threshold: must be a finite number, got inf"),
    ({"mobil": {"decision_interval": 0.0}}, "traffic.mobil.decision_interval: must be a finite number > 0"),
    ({"mobil": {"cooldown": -1.0}}, "traffic.mobil.cooldown: must be a finite number >= 0"),
    ({"ego_model": {"comfort_decel": 0.0}}, "traffic.ego_model.comfort_decel: must be a finite number > 0"),
    ({"placement": {"jitter": 1.5}}, "traffic.placement.jitter: must be a finite number in [0, 1]"),
    ({"placement": {"start_decel": math.nan}}, "traffic.placement.start_decel: must be a finite number >= 0"),
])
def test_bad_traffic_names_the_key_and_what_it_allows(traffic, message):
    with pytest.raises(ConfigError) as err:
        resolve_traffic_config(traffic, None, LOOP, 3)
    assert str(err.value).startswith(message), str(err.value)


@pytest.mark.parametrize("count, length, lanes, message", [
    (-1, LOOP, 3, "vehicles_count: must be null or an integer >= 0"),
    (2.5, LOOP, 3, "vehicles_count: must be null or an integer >= 0"),
    (True, LOOP, 3, "vehicles_count: must be null or an integer >= 0"),
    (100000, LOOP, 3, "vehicles_count: 100000 cars do not fit on 3 lane(s)"),
    (None, math.inf, 3, "road_length: must be a finite number > 0"),
    (None, -5.0, 3, "road_length: must be a finite number > 0"),
    (None, LOOP, 0, "lanes: must be an integer >= 1"),
])
def test_bad_counts_and_roads_name_the_argument(count, length, lanes, message):
    with pytest.raises(ConfigError) as err:
        resolve_traffic_config("medium", count, length, lanes)
    assert str(err.value).startswith(message), str(err.value)


# --- the drivers' configs: the same mechanism ------------------------------------------------------

def test_driver_schemas_cover_every_key_of_their_yaml():
    from agents.fsm import FSM_SCHEMA
    from agents.mobil import MOBIL_SCHEMA
    from envs.config import load_yaml, schema_gaps
    for name, schema in (("fsm.yaml", FSM_SCHEMA), ("mobil.yaml", MOBIL_SCHEMA)):
        assert schema_gaps(load_yaml(name), schema) == ([], []), name


@pytest.mark.parametrize("make, overrides, key", [
    ("fsm", {"ttc_min": float("nan")}, "fsm.ttc_min"),
    ("fsm", {"prospect": {"horizon": 0.0}}, "fsm.prospect.horizon"),
    ("fsm", {"constraint": {"margin": -1.0}}, "fsm.constraint.margin"),
    ("mobil", {"idm": {"max_decel": 2.0}}, "mobil.idm.max_decel"),
    ("mobil", {"threshold": float("inf")}, "mobil.threshold"),
    ("mobil", {"politness": 0.5}, "mobil.politness"),
])
def test_driver_configs_refuse_bad_values_naming_the_key(make, overrides, key):
    import agents
    with pytest.raises(ValueError, match=re.escape(key)):
        agents.make(make, **overrides)
