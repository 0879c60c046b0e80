"""Seed splits (envs/scenarios.py, configs/scenarios.yaml): every scenario's train / validation /
test ranges, refused when they overlap, `evaluate --split` picking seeds inside one, and training
that never plays a seed outside `train`."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
import yaml

from envs.config import ConfigError
from envs.env import HighwayLoopEnv
from envs.mixture import ScenarioMixtureEnv
from envs.scenarios import (
    SPLITS,
    checked_splits,
    configs_folder,
    load_suite,
    read_suite,
    split_seeds,
)
from training import cli
from training.train import make_vec_env, resolve_config


def test_every_shipped_scenario_names_its_three_splits_and_they_never_overlap():
    raw = yaml.safe_load((configs_folder() / "scenarios.yaml").read_text())
    for name, entry in raw["scenarios"].items():
        splits = entry["splits"]
        assert set(splits) == set(SPLITS), name
        spans = sorted(tuple(splits[s]) for s in SPLITS)
        assert all(a[1] < b[0] for a, b in itertools.pairwise(spans)), name
        assert load_suite().scenarios[name].splits == {s: tuple(splits[s]) for s in SPLITS}


@pytest.mark.parametrize("splits, named", [
    ({"train": [0, 100], "validation": [50, 200], "test": [300, 400]}, "splits.validation"),   # overlapping
    ({"train": [0, 100], "validation": [200, 300]}, "splits"),                                  # one missing
    ({"train": [0, 100], "validation": [200, 300], "test": [300, 400]}, "splits.test"),        # a shared seed
    ({"train": [100, 0], "validation": [200, 300], "test": [400, 500]}, "splits.train"),       # first > last
    ({"train": [0, 100], "validation": [200, 300], "test": [400, -1]}, "splits.test"),
    ({"train": [0, 100], "validation": [200, 300], "test": [400, 500], "dev": [600, 700]}, "splits"),
])
def test_bad_splits_are_refused_by_name(splits, named):
    with pytest.raises(ConfigError, match=named):
        checked_splits(splits, "splits")
    data = {"version": 0, "scenarios": {"mine": {"version": 0, "config": {}, "splits": splits}}}
    with pytest.raises(ConfigError, match="scenarios.mine.splits"):
        read_suite(data, "my-suite.yaml")


def test_split_seeds_start_at_the_split_and_stay_inside_it():
    splits = load_suite().splits
    first, last = splits["test"]
    assert split_seeds(splits, "test", 3) == [first, first + 1, first + 2]
    assert split_seeds(splits, "test", 2, seed=first + 10) == [first + 10, first + 11]
    with pytest.raises(ConfigError, match="leave the test split"):
        split_seeds(splits, "test", 5, seed=last - 2)
    with pytest.raises(ConfigError, match="leave the test split"):
        split_seeds(splits, "test", 1, seed=splits["validation"][0])
    with pytest.raises(ConfigError, match="unknown split 'dev'"):
        split_seeds(splits, "dev", 1)


def test_evaluate_on_the_test_split_plays_its_seeds_and_records_the_split(tmp_path):
    out = tmp_path / "run"
    code = cli.main(["evaluate", "--scenario", "light", "--split", "test", "--agents", "idm", "--episodes", "2",
                     "--env-config", "time_limit=4", "--out", str(out), "--jobs", "1", "--no-plots"])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())["config"]
    first = load_suite().scenarios["light"].splits["test"][0]
    assert summary["split"] == "test" and summary["seeds"] == [first, first + 1]
    assert summary["suite_version"] == load_suite().version


def test_evaluate_refuses_seeds_outside_the_split_before_any_work(tmp_path, capsys):
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as exc:
        cli.main(["evaluate", "--split", "test", "--seed", "5", "--agents", "idm", "--episodes", "1",
                  "--out", str(out)])
    assert exc.value.code == 2
    assert "leave the test split" in capsys.readouterr().err and not out.exists()


def _seeds_reset_with(monkeypatch) -> list:
    seen = []
    original = HighwayLoopEnv.reset

    def spy(self, *, seed=None, options=None):
        seen.append(seed)
        return original(self, seed=seed, options=options)

    monkeypatch.setattr(HighwayLoopEnv, "reset", spy)
    return seen


def test_the_training_envs_play_only_train_seeds(monkeypatch):
    cfg = resolve_config("ppo", training={"n_envs": 2}, env_sets=["time_limit=3"])
    seen = _seeds_reset_with(monkeypatch)  # (after the config's check, which builds one env)
    vec = make_vec_env(cfg["env"], 2, "HighwayLoop-v0", vec_env="dummy")
    vec.seed(cfg["training"]["seed"])
    vec.reset()
    for _ in range(8):  # past the time limit: the envs reset themselves, unseeded
        vec.step(np.zeros(2, dtype=np.int64))
    first, last = load_suite().splits["train"]
    seeded = [s for s in seen if s is not None]
    assert len(seeded) == 2 and all(first <= s <= last for s in seeded)
    assert len(seen) > 2  # the automatic resets continue the generator instead


def test_a_scenario_mixture_draws_its_episodes_from_the_train_split(monkeypatch):
    seen = _seeds_reset_with(monkeypatch)
    env = ScenarioMixtureEnv({"scenarios": ["light", "heavy"]}, {"time_limit": 2.0})
    for seed in range(4):
        env.reset(seed=seed)
    first, last = load_suite().splits["train"]
    assert len(seen) == 4 and all(first <= s <= last for s in seen)


def test_a_periodic_evaluation_outside_validation_is_refused_by_name():
    with pytest.raises(ConfigError, match="training.eval_seed.*validation split"):
        resolve_config("ppo", training={"eval_seed": load_suite().splits["test"][0]})


def test_the_test_population_widens_the_drivers_and_keeps_the_scenario():
    suite = load_suite()
    slow = suite.scenarios["slow"]
    other = suite.population(slow, "test")
    drivers = other.env_config()["traffic"]
    assert other.name == "slow" and suite.population(slow, "train") is slow
    from envs.sim.traffic_config import resolve_traffic_config
    own = resolve_traffic_config(slow.env_config()["traffic"], None, 6946.0, 3)["drivers"]
    theirs = resolve_traffic_config(drivers, None, 6946.0, 3)["drivers"]
    assert theirs["desired_speed_mph"] == own["desired_speed_mph"]           # what makes it `slow` stays
    assert theirs["time_headway"] != own["time_headway"] and theirs["assertive_share"] > own["assertive_share"]
    with pytest.raises(ConfigError, match="unknown population 'rush'"):
        suite.population(slow, "rush")


def test_a_bad_population_is_refused_by_name():
    data = {"version": 0, "scenarios": {"mine": {"version": 0, "config": {}}},
            "populations": {"odd": {"drivers": {"politeness": [0.9, 0.1]}}}}
    with pytest.raises(ConfigError, match="populations.odd"):
        read_suite(data, "my-suite.yaml")
    with pytest.raises(ConfigError, match="population name 'train'"):
        read_suite({**data, "populations": {"train": {"drivers": {}}}}, "my-suite.yaml")


def test_evaluate_records_the_population(tmp_path):
    out = tmp_path / "run"
    assert cli.main(["evaluate", "--scenario", "light", "--population", "test", "--split", "test", "--agents", "idm",
                     "--episodes", "1", "--env-config", "time_limit=3", "--out", str(out), "--jobs", "1",
                     "--no-plots"]) == 0
    assert json.loads((out / "summary.json").read_text())["config"]["population"] == "test"
