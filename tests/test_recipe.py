"""The training recipe: the scenario mixture (seeding, weights, density scales, shared spaces),
its config checks, the recipe's config file, and the DQN / A2C baselines from training to
``evaluate``."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest
import yaml

import agents
import envs.mixture as mixture_module
from envs.config import ConfigError, load_yaml, schema_gaps
from envs.mixture import EPISODE_SEEDS, ScenarioMixtureEnv, resolve_mixture
from envs.scenarios import load_suite
from training import cli
from training.train import (RUN_SCHEMA, TRAINING_SCHEMA, evaluation_plan, hyper_schema, hyperparameter_defaults,
                            resolve_config, train)

SHORT = {"time_limit": 12.0}


def _rollout(env, seed: int, steps: int = 4) -> tuple[str, list]:
    obs, info = env.reset(seed=seed)
    seen = [obs.copy()]
    for k in range(steps):
        obs, reward, terminated, truncated, step_info = env.step(k % 2)
        seen += [obs.copy(), reward, step_info["speed"]]
    return info["scenario"], seen


# --- the mixture env ----------------------------------------------------------------------------

def test_the_same_seed_gives_the_same_episode_and_other_seeds_other_scenarios():
    mix = {"scenarios": ["light", "heavy", "cut-ins"], "density_scales": [0.8, 1.0]}
    a, b = ScenarioMixtureEnv(mix, SHORT), ScenarioMixtureEnv(mix, SHORT)
    name_a, seen_a = _rollout(a, 7)
    _rollout(a, 8)                       # another episode in between changes nothing
    name_b, seen_b = _rollout(b, 7)
    assert name_a == name_b
    for x, y in zip(seen_a, seen_b, strict=True):
        assert np.array_equal(x, y)
    again, seen_again = _rollout(a, 7)
    assert again == name_a and all(np.array_equal(x, y) for x, y in zip(seen_a, seen_again, strict=True))
    drawn = {_rollout(a, seed, steps=0)[0] for seed in range(12)}
    assert len(drawn) == 3                   # every scenario of the mixture comes up


def test_resets_without_a_seed_continue_the_sequence_and_stay_apart_from_evaluation_seeds():
    mix = {"scenarios": ["light", "medium"], "density_scales": [1.0]}
    a, b = ScenarioMixtureEnv(mix, SHORT), ScenarioMixtureEnv(mix, SHORT)
    a.reset(seed=3)
    b.reset(seed=3)
    seeds = []
    for _ in range(5):
        obs_a, info_a = a.reset()
        obs_b, info_b = b.reset()
        assert info_a["scenario"] == info_b["scenario"] and np.array_equal(obs_a, obs_b)
        seeds.append(a.env.np_random_seed)
    assert len(set(seeds)) == 5 and all(EPISODE_SEEDS[0] <= s < EPISODE_SEEDS[1] for s in seeds)


def test_scenarios_come_up_as_often_as_their_weights_say():
    env = ScenarioMixtureEnv({"scenarios": {"light": 3.0, "medium": 1.0}}, SHORT)
    counts = Counter(env.reset(seed=seed)[1]["scenario"] for seed in range(400))
    share = counts["light"] / 400
    assert abs(share - 0.75) < 0.07, counts       # 0.75 ± 3 binomial standard deviations (0.022)


def test_each_episode_runs_its_scenario_at_its_density_scale():
    env = ScenarioMixtureEnv({"scenarios": ["heavy", "long-vehicles"], "density_scales": [0.5, 1.25]}, SHORT)
    suite = load_suite()
    seen = set()
    for seed in range(16):
        _, info = env.reset(seed=seed)
        name, scale = info["scenario"], info["density_scale"]
        world = env.env.world
        alone = ScenarioMixtureEnv({"scenarios": [name]}, SHORT)
        alone.reset(seed=0)
        cars_at_scale_1 = len(alone.env.world.traffic.length)
        assert len(world.traffic.length) == pytest.approx(cars_at_scale_1 * scale, abs=1)
        expected = suite.scenarios[name].env_config(SHORT)
        assert env.config["latency_ticks"] == expected["latency_ticks"] and env.config["map"] == expected["map"]
        if name == "long-vehicles":      # the scenario's drivers kept under the scaled density
            assert float(np.max(world.traffic.length)) > 6.0
        seen.add((name, scale))
    assert len(seen) == 4


def test_the_overrides_reach_every_scenario_and_the_masks_are_the_episode_env():
    env = ScenarioMixtureEnv({"scenarios": ["latency", "bends"]}, {"time_limit": 12.0, "reward": {"override": -2.0}})
    for seed in range(6):
        _, info = env.reset(seed=seed)
        assert env.config["reward"]["override"] == -2.0 and env.config["time_limit"] == 12.0
        assert np.array_equal(env.action_masks(), info["action_mask"])
        assert env.config["latency_ticks"] == (25 if info["scenario"] == "latency" else 10)


def test_a_mixture_whose_spaces_differ_is_refused(tmp_path, monkeypatch):
    text = {"version": 0, "scenarios": {
        "plain": {"version": 0, "config": {"traffic": "light"}},
        "wide": {"version": 0, "config": {"traffic": "light", "observation": {"type": "kinematics"}}}}}
    path = tmp_path / "suite.yaml"
    path.write_text(yaml.safe_dump(text))
    suite = load_suite(path)
    monkeypatch.setattr(mixture_module, "load_suite", lambda: suite)
    with pytest.raises(ConfigError, match="mixture.scenarios: 'wide' gives observations .* must share their spaces"):
        ScenarioMixtureEnv({"scenarios": ["plain", "wide"]}, SHORT)


@pytest.mark.parametrize("mixture, message", [
    ({"scenarios": ["light", "fog"]}, "mixture.scenarios: unknown scenario 'fog'"),
    ({"scenarios": []}, "mixture.scenarios: name at least one scenario"),
    ({"scenarios": {"light": 0}}, "mixture.scenarios: the weight of 'light' must be a finite number > 0"),
    ({"scenarios": ["light", "light"]}, "mixture.scenarios: a scenario is named twice"),
    ({"scenarios": "light"}, "mixture.scenarios: must be a list of scenario names or a mapping"),
    ({"scenarios": ["light"], "density_scales": [0.0]}, "mixture.density_scales"),
    ({"scenarios": ["light"], "densities": [1.0]}, "unknown key 'mixture.densities'"),
    ({}, "mixture.scenarios: name the scenarios to train on"),
])
def test_bad_mixtures_are_refused_naming_the_key(mixture, message):
    with pytest.raises(ConfigError, match=message):
        resolve_mixture(mixture)


def test_a_density_too_high_for_the_road_names_the_scenario():
    with pytest.raises(ConfigError, match="mixture: scenario 'heavy' at density scale 40"):
        ScenarioMixtureEnv({"scenarios": ["heavy"], "density_scales": [40.0]}, SHORT)


# --- the training configs -----------------------------------------------------------------------

@pytest.mark.parametrize("name", ["dqn.yaml", "a2c.yaml"])
def test_the_baselines_defaults_have_a_spec_for_every_key(name):
    defaults = load_yaml(name)
    assert schema_gaps(defaults["training"], TRAINING_SCHEMA) == ([], [])
    assert schema_gaps(defaults, RUN_SCHEMA)[0] == []
    algo = defaults["algo"]
    assert schema_gaps(hyperparameter_defaults(algo), hyper_schema(algo)) == ([], [])
    resolve_config(algo)                      # the shipped defaults pass their own checks


def test_the_recipe_resolves_to_a_mixture_with_its_evaluation_on_every_scenario():
    cfg = resolve_config(config_file="configs/recipe.yaml")
    assert cfg["algo"] == "maskable_ppo" and cfg["training"]["timesteps"] >= 1_000_000
    names = list(cfg["mixture"]["scenarios"])
    tasks = set(load_suite().suites["tasks"])  # (the recipe predates the task scenarios: not in its mixture yet)
    assert set(names) == set(load_suite().scenarios) - tasks
    assert cfg["env"]["reward"]["override"] <= -1.0         # kept as overrides, not the env in full
    assert "traffic" not in cfg["env"]
    plan = evaluation_plan(cfg)
    assert [name for name, _, _ in plan] == names
    seeds = [s for _, _, group in plan for s in group]
    assert sorted(seeds) == list(range(10000, 10000 + cfg["training"]["eval_episodes"]))
    assert all(config["reward"]["override"] == cfg["env"]["reward"]["override"] for _, config, _ in plan)


@pytest.mark.parametrize("args, message", [
    (["--set", "mixture.scenarios=[light, fog]"], "mixture.scenarios: unknown scenario 'fog'"),
    (["--set", "mixture.density_scales=[-1.0]"], "mixture.density_scales"),
    (["--env-config", "reward.override=abc"], "reward.override"),
])
def test_bad_recipe_keys_stop_before_training(tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as stop:
        cli.main(["train", "--config", "configs/recipe.yaml", "--out", str(tmp_path / "run"), *args])
    assert stop.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("algo, sets, message", [
    ("dqn", ["exploration_final_eps=1.5"], "hyperparameters.exploration_final_eps: must be a finite number >= 0 and <= 1"),
    ("dqn", ["gradient_steps=0"], "hyperparameters.gradient_steps: must be >= 1, or -1"),
    ("dqn", ["buffer_size=0"], "hyperparameters.buffer_size: must be an integer >= 1"),
    ("dqn", ["clip_range=0.2"], "--set clip_range: unknown key for dqn"),
    ("a2c", ["rms_prop_eps=0"], "hyperparameters.rms_prop_eps: must be a finite number > 0"),
    ("a2c", ["batch_size=64"], "--set batch_size: unknown key for a2c"),
])
def test_bad_baseline_hyperparameters_are_refused_naming_the_key(algo, sets, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(")):
        resolve_config(algo, sets=sets)


# --- training runs ------------------------------------------------------------------------------

def test_a_tiny_mixture_run_evaluates_each_scenario(tmp_path):
    cfg = resolve_config(config_file="configs/recipe.yaml",
                         sets=["n_steps=64", "batch_size=32", "n_epochs=1", "mixture.scenarios=[light, cut-ins]"],
                         env_sets=["time_limit=12"],
                         training={"timesteps": 128, "n_envs": 1, "eval_freq": 128, "eval_episodes": 2,
                                   "checkpoint_freq": 0})
    metrics = train(cfg, tmp_path / "run", progress=False)
    last = metrics["eval_history"][-1]
    assert set(last["scenarios"]) == {"light", "cut-ins"} and last["episodes"] == 2
    speeds = [r["mean_speed_mph"] for r in last["scenarios"].values()]
    assert last["mean_speed_mph"] == pytest.approx(np.mean(speeds))
    saved = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())
    assert saved["mixture"]["scenarios"] == {"light": 1.0, "cut-ins": 1.0}
    assert resolve_config(config_file=str(tmp_path / "run" / "config.yaml"))["mixture"] == saved["mixture"]


@pytest.mark.parametrize("algo, sets", [
    ("dqn", ["learning_starts=16", "batch_size=16", "buffer_size=500", "train_freq=2",
             "target_update_interval=32", "policy_kwargs.net_arch=[16, 16]"]),
    ("a2c", ["n_steps=8", "policy_kwargs.net_arch=[16, 16]"]),
])
def test_a_tiny_baseline_run_writes_a_model_evaluate_drives(tmp_path, algo, sets):
    cfg = resolve_config(algo, sets=sets, env_sets=["time_limit=12"],
                         training={"timesteps": 96, "n_envs": 1, "eval_freq": 0, "checkpoint_freq": 0})
    out = tmp_path / "run"
    metrics = train(cfg, out, progress=False)
    assert metrics["algo"] == algo and metrics["timesteps"] >= 96
    model = out / "model.zip"
    driver = agents.make(algo, path=str(model))
    assert driver.algo == algo and agents.make("ppo", path=str(model)).algo == algo
    other = "a2c" if algo == "dqn" else "dqn"
    with pytest.raises(ConfigError, match=f"holds a {algo} model, not a {other} one"):
        agents.make(other, path=str(model))
    ev = tmp_path / "eval"
    code = cli.main(["evaluate", "--agents", "idm", f"{algo}={model}", "--episodes", "1", "--jobs", "1",
                     "--env-config", "time_limit=12", "--no-plots", "--no-progress", "--out", str(ev)])
    assert code == 0
    rows = json.loads((ev / "summary.json").read_text())
    assert algo in json.dumps(rows)
    csv = (ev / "episodes.csv").read_text().splitlines()
    assert sum(line.split(",")[0] == algo for line in csv[1:]) == 1
