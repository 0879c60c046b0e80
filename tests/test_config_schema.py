"""The schema mechanism itself (envs/schema.py: resolve and the spec builders), on a toy family."""

import ast
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from envs.errors import ConfigError
from envs.schema import (choice, computed, flag, free, infer_schema, integer, mapping, merge,
                         number, numbers, pair, path, resolve, text)

DEFAULTS = {
    "width": 4.0,
    "lanes": 3,
    "lane": 1,
    "name": "loop",
    "kind": "scene",
    "enabled": True,
    "limit": None,
    "times": [1.0, 2.0],
    "spread": [0.2, 0.6],
    "gain": {"a": 1.0, "b": 2.0},
    "laps": 1,
    "duration": 60.0,
    "edge": 11.0,
    "extra": {"x": 1},
    "anything": "medium",
}

SCHEMA = {
    "width": number(gt=0),
    "lanes": integer(ge=1, le=8),
    "lane": integer(ge=0, lt="lanes"),
    "name": text(),
    "kind": choice("scene", "kinematics"),
    "enabled": flag(),
    "limit": number(gt=0, null=True),
    "times": numbers(gt=0),
    "spread": pair(ge=0, le=1),
    "gain.*": number(ge=0),
    "laps": integer(ge=1),
    "duration": number(gt=0, derive=lambda cfg, base: base["duration"] * cfg["laps"]),
    "edge": number(le=computed("the road's width", lambda c: c["width"] * c["lanes"]),
                   derive=lambda cfg, base: cfg["width"] * cfg["lanes"] - 1.0),
    "extra": mapping(),
    "anything": free(check=lambda v, c: None if v in ("medium", "heavy") else f"must be medium or heavy, got {v!r}"),
}


def toy(overrides=None):
    return resolve(DEFAULTS, overrides, SCHEMA, where="toy")


def test_defaults_come_back_unchanged_and_unshared():
    cfg = toy()
    assert cfg == DEFAULTS
    cfg["times"].append(3.0)
    cfg["gain"]["a"] = 9.0
    assert DEFAULTS["times"] == [1.0, 2.0] and DEFAULTS["gain"]["a"] == 1.0


def test_values_come_back_as_plain_python():
    cfg = toy({"width": np.int64(3), "lanes": np.int16(2), "enabled": np.bool_(False), "limit": np.float32(2.5),
               "times": np.array([0.5, 1.5]), "spread": (0, 1), "kind": np.str_("kinematics")})
    assert cfg["width"] == 3.0 and type(cfg["width"]) is float
    assert cfg["lanes"] == 2 and type(cfg["lanes"]) is int
    assert cfg["enabled"] is False and cfg["limit"] == 2.5 and type(cfg["limit"]) is float
    assert cfg["times"] == [0.5, 1.5] and all(type(t) is float for t in cfg["times"])
    assert cfg["spread"] == [0.0, 1.0] and type(cfg["kind"]) is str


@pytest.mark.parametrize("overrides, message", [
    ({"wdth": 1.0}, "unknown key 'toy.wdth'; known keys here: anything, duration, edge"),
    ({"gain": {"c": 1.0}}, "unknown key 'toy.gain.c'; known keys here: a, b"),
    ({"gain": 3}, "toy.gain: must be a mapping (keys: a, b), got 3"),
    ({"width": math.nan}, "toy.width: must be a finite number > 0, got nan"),
    ({"width": -math.inf}, "toy.width: must be a finite number > 0, got -inf"),
    ({"width": True}, "toy.width: must be a finite number > 0, got True"),
    ({"width": "4"}, "toy.width: must be a finite number > 0, got '4'"),
    ({"width": 10 ** 400}, "toy.width: must be a finite number > 0"),
    ({"lanes": 2.0}, "toy.lanes: must be an integer in [1, 8], got 2.0"),
    ({"lanes": 9}, "toy.lanes: must be an integer in [1, 8], got 9"),
    ({"lanes": np.bool_(True)}, "toy.lanes: must be an integer in [1, 8]"),
    ({"lane": 3}, "toy.lane: must be an integer >= 0 and < 3 (lanes), got 3"),
    ({"name": 3}, "toy.name: must be a string, got 3"),
    ({"kind": "pixels"}, "toy.kind: must be one of 'scene', 'kinematics', got 'pixels'"),
    ({"enabled": 1}, "toy.enabled: must be true or false, got 1"),
    ({"limit": 0.0}, "toy.limit: must be null or a finite number > 0, got 0.0"),
    ({"times": []}, "toy.times: must be a non-empty list of finite numbers, each > 0, got []"),
    ({"times": [1.0, math.inf]}, "toy.times: must be a non-empty list of finite numbers, each > 0"),
    ({"times": 1.0}, "toy.times: must be a non-empty list"),
    ({"spread": [0.6, 0.2]}, "toy.spread: must be [low, high]: two finite numbers with low <= high, each in [0, 1]"),
    ({"spread": [0.2, 1.5]}, "toy.spread: must be [low, high]: two finite numbers with low <= high, each in [0, 1]"),
    ({"spread": [0.2]}, "toy.spread: must be [low, high]"),
    ({"gain": {"b": -1.0}}, "toy.gain.b: must be a finite number >= 0, got -1.0"),
    ({"edge": 13.0}, "toy.edge: must be a finite number <= 12 (the road's width), got 13.0"),
    ({"extra": [1]}, "toy.extra: must be a mapping, got [1]"),
    ({"anything": "light"}, "toy.anything: must be medium or heavy, got 'light'"),
    ({"laps": 0}, "toy.laps: must be an integer >= 1, got 0"),
])
def test_bad_values_name_the_key_and_what_it_allows(overrides, message):
    with pytest.raises(ConfigError) as err:
        toy(overrides)
    assert str(err.value).startswith(message), str(err.value)
    assert isinstance(err.value, ValueError)


def test_a_key_is_reported_under_its_own_name_not_under_a_key_computed_from_it():
    """``lane`` comes first but is checked against ``lanes``: a bad ``lanes`` is ``lanes``'s error."""
    defaults = {"lane": 1, "lanes": 3, "width": 4.0}
    schema = {"lane": integer(ge=0, lt="lanes"),
              "lanes": integer(ge=1, le=computed("the width", lambda c: c["width"])),
              "width": number(gt=0)}
    with pytest.raises(ConfigError, match=r"^toy\.lanes: must be an integer >= 1 and <= 4 \(the width\), got 5"):
        resolve(defaults, {"lanes": 5, "lane": 6}, schema, where="toy")
    with pytest.raises(ConfigError, match=r"^toy\.lane: must be an integer >= 0 and < 4 \(lanes\), got 6"):
        resolve(defaults, {"lanes": 4, "lane": 6}, schema, where="toy")


def test_derived_keys_follow_what_they_derive_from_unless_set():
    assert toy({"laps": 3})["duration"] == 180.0
    assert toy({"laps": 3, "duration": 10.0})["duration"] == 10.0
    assert toy({"lanes": 4})["edge"] == 15.0
    assert toy({"lanes": 4, "edge": 12.5})["edge"] == 12.5
    with pytest.raises(ConfigError, match=r"^toy\.duration: "):  # a derived value is checked too
        resolve({**DEFAULTS, "duration": math.inf}, {"laps": 2}, SCHEMA, where="toy")


def test_free_and_mapping_entries_are_taken_whole():
    cfg = toy({"extra": {"y": 2}, "anything": "heavy"})
    assert cfg["extra"] == {"y": 2} and cfg["anything"] == "heavy"


def test_without_where_the_keys_are_bare():
    with pytest.raises(ConfigError, match=r"^unknown key 'wdth'"):
        resolve(DEFAULTS, {"wdth": 1.0}, SCHEMA)
    with pytest.raises(ConfigError, match=r"^config: must be a mapping"):
        resolve(DEFAULTS, [1], SCHEMA)


def test_keys_without_a_spec_are_held_to_their_defaults_kind():
    cfg = resolve(DEFAULTS, {"width": 3, "lanes": np.int64(2), "times": [1, 2]}, {})
    assert type(cfg["width"]) is float and type(cfg["lanes"]) is int and cfg["times"] == [1.0, 2.0]
    for bad in ({"width": math.nan}, {"lanes": 2.5}, {"enabled": "yes"}, {"name": 1}, {"times": []},
                {"gain": {"a": "x"}}):
        key = next(iter(bad))
        with pytest.raises(ConfigError, match=rf"^{key}[.:]"):
            resolve(DEFAULTS, bad, {})


def test_merge_keeps_its_old_contract():
    """The shim the drivers still call: kinds from the defaults, ``free_keys`` taken whole."""
    cfg = merge(DEFAULTS, {"width": 5, "anything": {"x": 1}}, where="toy", free_keys=frozenset({"anything"}))
    assert cfg["width"] == 5.0 and cfg["anything"] == {"x": 1}
    with pytest.raises(ValueError, match=r"unknown key 'toy\.wdth'"):
        merge(DEFAULTS, {"wdth": 1.0}, where="toy")
    with pytest.raises(ValueError, match=r"^laps: "):
        merge(DEFAULTS, {"laps": "two"})


def test_number_options_for_other_families():
    """``from_text`` reads YAML 1.1's ``3e-4`` (a str); ``as_float=False`` keeps ints as ints."""
    assert number(gt=0, from_text=True).parse("3e-4", "lr") == 3e-4
    assert numbers(gt=0, from_text=True).parse(["1e6", 2], "times") == [1e6, 2.0]
    with pytest.raises(ConfigError, match=r"times: must be a non-empty list of finite numbers, each > 0, got \['1e6'\]"):
        numbers(gt=0).parse(["1e6"], "times")
    with pytest.raises(ConfigError, match="lr: must be a finite number > 0, got 'fast'"):
        number(gt=0, from_text=True).parse("fast", "lr")
    loose = infer_schema({"lanes_count": 4, "duration": 40.0, "observation": {"type": "Kinematics"}},
                         sections=False, loose_numbers=True)
    assert type(loose["lanes_count"].parse(np.int64(5), "lanes_count")) is int
    assert loose["lanes_count"].parse(4.5, "lanes_count") == 4.5
    assert loose["observation"].parse({"type": "Other"}, "observation") == {"type": "Other"}
    assert path().parse(np.str_("x.csv"), "map") == "x.csv"


# --- where the mechanism sits: under every family, importing none --------------------------------

ROOT = Path(__file__).resolve().parents[1]


def _imports(relative: str) -> tuple[set[str], list[str]]:
    """(the project modules a file imports at its top level, the imports inside its functions)."""
    tree = ast.parse((ROOT / relative).read_text(encoding="utf-8"))
    inner = [f"{relative}:{node.lineno}" for fn in ast.walk(tree) if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef))
             for node in ast.walk(fn) if isinstance(node, (ast.Import, ast.ImportFrom))]
    top = {node.module for node in tree.body if isinstance(node, ast.ImportFrom) and node.module}
    top |= {alias.name for node in tree.body if isinstance(node, ast.Import) for alias in node.names}
    return {m for m in top if m.split(".")[0] in ("envs", "agents", "training")}, inner


def test_the_config_modules_import_one_way():
    """errors <- schema <- the traffic's schema <- the env's schema: none imports one above it."""
    assert _imports("envs/errors.py")[0] == set()
    assert _imports("envs/schema.py")[0] == {"envs.errors"}
    assert _imports("envs/sim/traffic_config.py")[0] == {"envs.errors", "envs.schema"}
    assert {"envs.schema", "envs.sim.traffic_config"} <= _imports("envs/config.py")[0]


@pytest.mark.parametrize("relative", ["envs/errors.py", "envs/schema.py", "envs/config.py", "envs/sim/traffic_config.py",
                                      "envs/scenarios.py", "envs/scenario_env.py", "envs/maps.py", "envs/mixture.py",
                                      "envs/task.py", "envs/units.py", "agents/__init__.py", "agents/base.py",
                                      "agents/baselines.py", "agents/mobil.py", "agents/policy_step.py"])
def test_config_and_scenario_modules_import_at_the_top_and_nothing_private(relative):
    top, inner = _imports(relative)
    assert inner == [], f"imports inside functions: {inner}"
    tree = ast.parse((ROOT / relative).read_text(encoding="utf-8"))
    private = [f"{node.module}.{alias.name}" for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
               for alias in node.names if alias.name.startswith("_") and not alias.name.startswith("__")]
    assert private == [], f"private names imported: {private}"


def test_import_envs_registers_the_ids_without_the_simulator():
    """``import envs`` (the config, the scenarios, their ids) loads no numba: a process can still
    choose numba's threads after it; the scenario ids' entry point loads the env at its first make."""
    code = ("import sys, gymnasium, envs; assert 'numba' not in sys.modules, 'numba'; "
            "assert 'envs.env' not in sys.modules; spec = gymnasium.spec('HighwayLoop-slow-v0'); "
            "assert spec.entry_point == 'envs.scenario_env:make_env', spec.entry_point")
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert run.returncode == 0, run.stderr
