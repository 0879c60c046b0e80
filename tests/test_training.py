"""Training: the run folder of PPO and MaskablePPO, reloading the policy, Ctrl-C, and the checks
of the config that must fail before any training starts."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import yaml

import agents
import envs  # noqa: F401  (registers HighwayLoop-v0)
from envs import Behaviour
from envs.config import ConfigError, load_yaml, schema_gaps
from training import cli
from training.overrides import parse_value
from training.train import (HYPER_SCHEMA, RUN_SCHEMA, TRAINING_SCHEMA, hyperparameter_defaults, resolve_config,
                            train)

TINY = ["n_steps=64", "batch_size=32", "n_epochs=2", "policy_kwargs.net_arch=[16, 16]"]
SHORT_ENV = ["time_limit=12"]


def _tiny(algo: str, **training) -> dict:
    base = {"timesteps": 192, "n_envs": 1, "eval_freq": 128, "eval_episodes": 1, "checkpoint_freq": 64}
    return resolve_config(algo, sets=TINY, env_sets=SHORT_ENV, training={**base, **training})


def _first_step():
    env = gym.make("HighwayLoop-v0", config={"time_limit": 12.0})
    obs, info = env.reset(seed=3)
    env.close()
    return obs, info


def test_ppo_run_folder_is_complete_and_the_model_drives(tmp_path):
    out = tmp_path / "run"
    metrics = train(_tiny("ppo"), out, progress=False)
    for name in ("config.yaml", "model.zip", "best.zip", "metrics.json", "learning_curve.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert (out / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    names = {p.name for p in (out / "checkpoints").iterdir()}
    assert {n for n in names if n.startswith(("model_", "run_"))} == {
        f"{kind}_{steps}_steps.{ext}" for steps in (64, 128, 192) for kind, ext in (("model", "zip"), ("run", "json"))}
    assert {n for n in names if n.startswith("best_")} <= {f"best_{steps}_steps.zip" for steps in (64, 128, 192)}
    assert not any(n.startswith("replay_buffer_") for n in names)   # PPO has none
    assert any((out / "tb").rglob("events.out.tfevents.*"))

    saved = json.loads((out / "metrics.json").read_text())
    assert saved == json.loads(json.dumps(metrics))
    assert saved["timesteps"] == 192 and saved["interrupted"] is False
    assert saved["wall_time"] > 0 and saved["steps_per_second"] > 0
    assert saved["eval_seeds"] == [10000]
    assert [h["timesteps"] for h in saved["eval_history"]] == [0, 128, 192]
    for h in saved["eval_history"]:
        assert 0 < h["mean_speed_mph"] <= 50.0 and h["incidents"] >= 0 and np.isfinite(h["reward"])
    assert saved["best"] in saved["eval_history"]

    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["algo"] == "ppo" and cfg["hyperparameters"]["n_steps"] == 64
    assert cfg["env"]["time_limit"] == 12 and cfg["env"]["traffic"] == "medium"  # the env in full
    assert resolve_config(config_file=str(out / "config.yaml")) == cfg           # it re-runs as it was

    obs, info = _first_step()
    for name in ("model.zip", "best.zip"):
        agent = agents.make("ppo", path=str(out / name))
        assert agent.name == "ppo"
        agent.reset(0)
        action = agent.act(obs, info)
        assert isinstance(action, Behaviour) and action == agent.act(obs, info)  # deterministic


def test_maskable_ppo_through_the_cli_with_two_envs(tmp_path, capsys):
    out = tmp_path / "mask"
    code = cli.main(["train", "--algo", "maskable_ppo", "--timesteps", "128", "--n-envs", "2",
                     "--eval-freq", "128", "--eval-episodes", "1", "--checkpoint-freq", "0", "--no-progress",
                     "--out", str(out), *sum((["--set", s] for s in TINY), []), "--env-config", "time_limit=12"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "128 timesteps" in printed and "steps/s" in printed
    for name in ("config.yaml", "model.zip", "best.zip", "metrics.json", "learning_curve.png"):
        assert (out / name).is_file(), name
    m = json.loads((out / "metrics.json").read_text())
    assert m["algo"] == "maskable_ppo" and m["n_envs"] == 2 and m["timesteps"] == 128

    agent = agents.make("ppo", path=str(out / "best.zip"))
    assert agent.name == "maskable_ppo"
    obs, info = _first_step()
    only_acc = dict(info, action_mask=np.array([True, False, False, False, False]))
    assert agent.act(obs, only_acc) == Behaviour.ACC          # the mask is obeyed
    only_left = dict(info, action_mask=np.array([False, False, False, True, False]))
    assert agent.act(obs, only_left) == Behaviour.LANE_CHANGE_LEFT
    with pytest.raises(ValueError, match="holds a maskable_ppo model"):
        agents.make("ppo", path=str(out / "best.zip"), algo="ppo")


def test_ctrl_c_saves_what_it_has(tmp_path):
    from stable_baselines3.common.callbacks import BaseCallback

    class CtrlC(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps >= 100:
                raise KeyboardInterrupt
            return True

    out = tmp_path / "stopped"
    metrics = train(_tiny("ppo", timesteps=100_000, checkpoint_freq=0), out, progress=False,
                    extra_callbacks=[CtrlC()])
    assert metrics["interrupted"] is True and metrics["timesteps"] == 100
    assert (out / "model.zip").is_file() and (out / "best.zip").is_file()
    assert json.loads((out / "metrics.json").read_text())["interrupted"] is True
    assert (out / "learning_curve.png").is_file()
    agents.make("ppo", path=str(out / "model.zip"))


@pytest.mark.parametrize("args, named", [
    (["--set", "learnin_rate=1e-4"], "learnin_rate"),
    (["--set", "gamma=1.5"], "gamma"),
    (["--set", "n_steps=many"], "n_steps"),
    (["--set", "device=cuda"], "device"),                # set by the trainer: always the CPU
    (["--set", "policy_kwargs.activation_fn=swish"], "activation_fn"),
    (["--env-config", "traffic=jammed"], "traffic"),
    (["--env-config", "no_such_key=1"], "no_such_key"),
    (["--env-config", "decision_period=0.013"], "decision_period"),
    (["--set", "learning_rate"], "KEY=VALUE"),
    (["--seed", "2147483640"], "leave the train split"),
    (["--config", "/no/such/config.yaml"], "--config"),
])
def test_bad_config_fails_before_training_naming_it(tmp_path, capsys, args, named):
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as exc:
        cli.main(["train", "--timesteps", "64", "--out", str(out), *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert named in err and "Traceback" not in err
    assert not out.exists()                               # nothing started, nothing written


def test_bad_cli_numbers_and_algo(capsys):
    for args in (["--timesteps", "0"], ["--n-envs", "-1"], ["--algo", "sac"]):
        with pytest.raises(SystemExit) as exc:
            cli.main(["train", *args])
        assert exc.value.code == 2
    assert "sac" in capsys.readouterr().err


def test_existing_run_folder_is_not_mixed_into(tmp_path, capsys):
    (tmp_path / "old.txt").write_text("x")
    with pytest.raises(SystemExit) as exc:
        cli.main(["train", "--timesteps", "64", "--set", "n_steps=64", "--out", str(tmp_path)])
    assert exc.value.code == 2 and "--overwrite" in capsys.readouterr().err


def test_command_line_values():
    assert parse_value("1e-4") == pytest.approx(1e-4) and isinstance(parse_value("1e-4"), float)
    assert parse_value("512") == 512 and isinstance(parse_value("512"), int)
    assert parse_value("[64, 64]") == [64, 64]
    assert parse_value("true") is True and parse_value("null") is None and parse_value("heavy") == "heavy"
    cfg = resolve_config("ppo", sets=["learning_rate=1e-4", "n_steps=512", "training.eval_episodes=2"],
                         env_sets=["traffic=heavy", "observation.type=kinematics"])
    assert cfg["hyperparameters"]["learning_rate"] == pytest.approx(1e-4)
    assert cfg["hyperparameters"]["n_steps"] == 512 and cfg["training"]["eval_episodes"] == 2
    assert cfg["env"]["traffic"] == "heavy" and cfg["env"]["observation"]["type"] == "kinematics"


def test_ppo_driver_rejects_missing_and_corrupt_files(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        agents.make("ppo", path=str(tmp_path / "missing.zip"))
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip at all")
    with pytest.raises(ValueError, match="not a stable-baselines3 model"):
        agents.make("ppo", path=str(bad))
    with pytest.raises(ValueError, match="model file"):
        agents.make("ppo")
    assert "ppo" in agents.available()


# --- the schemas of the training config ---------------------------------------------------------

@pytest.mark.parametrize("name", ["ppo.yaml", "maskable_ppo.yaml", "ppo_highway_env.yaml"])
def test_every_training_key_of_the_defaults_has_a_spec(name):
    defaults = load_yaml(name)
    assert schema_gaps(defaults["training"], TRAINING_SCHEMA) == ([], [])
    assert schema_gaps(defaults, RUN_SCHEMA)[0] == []       # (env_id may be left to its default)


def test_every_hyperparameter_of_both_algorithms_has_a_spec():
    gaps = {algo: schema_gaps(hyperparameter_defaults(algo), HYPER_SCHEMA) for algo in ("ppo", "maskable_ppo")}
    assert gaps["ppo"] == ([], [])
    assert gaps["maskable_ppo"] == ([], ["use_sde", "sde_sample_freq"])  # MaskablePPO has no gSDE


@pytest.mark.parametrize("sets, training, message", [
    (["n_steps=12.5"], {}, "hyperparameters.n_steps: must be an integer >= 1, got 12.5"),
    (["gamma=0"], {}, r"hyperparameters.gamma: must be a finite number in \(0, 1\], got 0"),
    (["learning_rate=inf"], {}, "hyperparameters.learning_rate: must be a finite number > 0, got inf"),
    (["learning_rate=abc"], {}, "hyperparameters.learning_rate: must be a finite number > 0, got 'abc'"),
    (["clip_range_vf=0"], {}, r"hyperparameters.clip_range_vf: must be null or a finite number > 0, got 0"),
    (["use_sde=true"], {}, r"hyperparameters.use_sde: must be false \(the action space is discrete\)"),
    (["normalize_advantage=1"], {}, "hyperparameters.normalize_advantage: must be true or false, got 1"),
    (["policy_kwargs=3"], {}, "hyperparameters.policy_kwargs: must be null or a mapping, got 3"),
    (["policy_kwargs.net_arch=[0]"], {}, r"hyperparameters.policy_kwargs.net_arch: must be a list of integers, "
                                         r"each >= 1, got \[0\]"),
    (["policy_kwargs.net_arch={pi: [8], qf: [8]}"], {}, "unknown key 'hyperparameters.policy_kwargs.net_arch.qf'"),
    (["policy_kwargs.net_arch={pi: [8], vf: [true]}"], {}, "hyperparameters.policy_kwargs.net_arch.vf: must be"),
    (["hyperparameters.foo=1"], {}, "unknown key 'hyperparameters.foo'; known keys here: batch_size"),
    (["hyperparameters.seed=1"], {}, "hyperparameters.seed: set by the trainer"),
    (["n_steps=1"], {"n_envs": 1}, r"hyperparameters.n_steps: n_steps \* n_envs must be >= 2, got 1 \* 1"),
    (["training.n_env=1"], {}, "unknown key 'training.n_env'; known keys here: best_by, checkpoint_freq"),
    ([], {"n_envs": 0}, "training.n_envs: must be an integer >= 1, got 0"),
    (["vec_env=threads"], {}, "training.vec_env: must be one of 'split', 'subproc', 'thread', 'dummy', got 'threads'"),
    ([], {"timesteps": True}, "training.timesteps: must be an integer >= 1, got True"),
    (["eval_freq=-1"], {}, r"training.eval_freq: must be an integer >= 0, got -1 \(0: no evaluation\)"),
    (["deterministic_eval=yes please"], {}, "training.deterministic_eval: must be true or false"),
    (["checkpoint_freq=null"], {}, "training.checkpoint_freq: must be an integer >= 0, got None"),
    (["policy=CnnPolicy"], {}, "policy: must be one of 'MlpPolicy', got 'CnnPolicy'"),
])
def test_each_bad_value_is_refused_naming_its_key(sets, training, message):
    with pytest.raises(ConfigError, match=message):
        resolve_config("ppo", sets=sets, training=training)


def test_the_training_envs_seeds_lie_in_the_train_split_apart_from_the_evaluations():
    from envs.scenarios import load_suite
    from training.train import training_seed

    first, last = load_suite().splits["train"]
    assert training_seed(0) == first and training_seed(7) == first + 7
    with pytest.raises(ConfigError, match="training.seed: the training envs' seed"):
        training_seed(last - first + 1)
    # the evaluation seeds (validation) can no longer meet them, whatever training.seed is
    assert resolve_config("ppo", training={"seed": 10000})["training"]["seed"] == 10000
    with pytest.raises(ConfigError, match="leave the train split"):
        resolve_config("ppo", training={"seed": last - first, "n_envs": 2})


@pytest.mark.parametrize("text, message", [
    ("algo: sac\n", "algo: must be one of 'ppo', 'maskable_ppo', 'dqn', 'a2c', got 'sac'"),
    ("env_id: racetrack-v0\n", "env_id: must be one of HighwayLoop-v0, highway-v0, highway-fast-v0"),
    ("polcy: MlpPolicy\n", "unknown key 'polcy'; known keys here: algo, env, env_id"),
    ("training: [1, 2]\n", r"training: must be null or a mapping, got \[1, 2\]"),
    ("hyperparameters: []\n", r"hyperparameters: must be null or a mapping, got \[\]"),   # before: taken as {}
    ("env: 3\n", "env: must be null or a mapping, got 3"),
    ("[1, 2]\n", "must hold a mapping of config keys, got list"),
    ("algo: [\n", "not valid YAML"),
])
def test_a_bad_config_file_is_named(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        resolve_config(config_file=str(path))


def test_a_config_file_names_only_what_it_changes(tmp_path):
    """What a file leaves out (all of it, in an empty file) takes the defaults: the training keys
    the algorithm's defaults file's, the env configs/env.yaml's; the hyper-parameters stay as
    given (the constructor fills in the rest). The YAML text form of a float is read as the number."""
    empty, short = tmp_path / "empty.yaml", tmp_path / "short.yaml"
    empty.write_text("")
    short.write_text("algo: maskable_ppo\ntraining: {n_envs: 1}\nhyperparameters: {learning_rate: 1e-4}\n"
                     "env: {traffic: light}\n")
    cfg = resolve_config(config_file=str(empty))
    assert cfg["algo"] == "ppo" and cfg["training"] == load_yaml("ppo.yaml")["training"]
    assert cfg["hyperparameters"] == {} and cfg["env"]["laps"] == load_yaml("env.yaml")["laps"]
    cfg = resolve_config(config_file=str(short))
    assert cfg["algo"] == "maskable_ppo" and cfg["env_id"] == "HighwayLoop-v0" and cfg["policy"] == "MlpPolicy"
    assert cfg["training"] == {**load_yaml("maskable_ppo.yaml")["training"], "n_envs": 1}
    assert cfg["hyperparameters"] == {"learning_rate": pytest.approx(1e-4)}
    assert type(cfg["hyperparameters"]["learning_rate"]) is float
    assert cfg["env"]["traffic"] == "light" and cfg["env"]["laps"] == 1      # the env in full


# --- what makes training fast changes nothing it learns -----------------------------------------

def _policy_parameters(path) -> dict:
    from sb3_contrib import MaskablePPO
    return {k: v.clone() for k, v in MaskablePPO.load(path, device="cpu").policy.state_dict().items()}


def test_masks_read_from_the_infos_are_the_envs_own():
    """Every step, across episode ends (the mask after an automatic reset is the reset's), the
    masks answered from the infos equal those the envs compute when asked."""
    from stable_baselines3.common.vec_env import DummyVecEnv
    from training.train import EnvFactory
    from training.vec_envs import ActionMasksFromInfo

    config = resolve_config("maskable_ppo", env_sets=["time_limit=6"])["env"]
    vec = ActionMasksFromInfo(DummyVecEnv([EnvFactory(config, False, "HighwayLoop-v0") for _ in range(2)]))
    vec.seed(7)
    vec.reset()
    rng = np.random.default_rng(0)
    seen, episode_ends = set(), 0
    for _ in range(40):
        answered = np.stack(vec.env_method("action_masks"))
        asked = np.stack(vec.venv.env_method("action_masks"))
        np.testing.assert_array_equal(answered, asked)
        seen.update(map(tuple, asked))
        actions = [int(rng.choice(np.flatnonzero(mask))) for mask in asked]
        _, _, dones, _ = vec.step(np.array(actions))
        episode_ends += int(dones.sum())
    vec.close()
    assert episode_ends >= 4 and len(seen) >= 2          # resets happened, and the masks did vary


def test_split_thread_and_sequential_vec_envs_step_like_dummy_vec_env():
    """Three envs stepped at once in threads, split between this process and a worker process,
    or one after the other with the infos copied dict by dict, give DummyVecEnv's transitions,
    step by step and across episode ends: observations, rewards, dones, the masks and terminal
    observations."""
    from stable_baselines3.common.vec_env import DummyVecEnv
    from training.split_vec_env import SplitVecEnv
    from training.train import EnvFactory, subprocess_start_method
    from training.vec_envs import SequentialVecEnv, ThreadVecEnv

    config = resolve_config("maskable_ppo", env_sets=["time_limit=5", "traffic=heavy"])["env"]

    def split(fns):
        return SplitVecEnv(fns[:2], [EnvFactory(config, True, "HighwayLoop-v0")],
                           start_method=subprocess_start_method())

    kinds = (DummyVecEnv, SequentialVecEnv, ThreadVecEnv, split)
    vecs = [kind([EnvFactory(config, False, "HighwayLoop-v0") for _ in range(3)]) for kind in kinds]
    for vec in vecs:
        vec.seed(11)
    first, *others = [vec.reset() for vec in vecs]
    for obs in others:
        np.testing.assert_array_equal(first, obs)
    rng = np.random.default_rng(3)
    episode_ends = 0
    for _ in range(24):
        actions = rng.integers(0, 5, size=3)
        (obs_a, rew_a, done_a, info_a), *rest = (vec.step(actions) for vec in vecs)
        for obs_b, rew_b, done_b, info_b in rest:
            np.testing.assert_array_equal(obs_a, obs_b)
            np.testing.assert_array_equal(rew_a, rew_b)
            np.testing.assert_array_equal(done_a, done_b)
            for a, b in zip(info_a, info_b, strict=True):
                assert a.keys() == b.keys()
                np.testing.assert_array_equal(a["action_mask"], b["action_mask"])
                if "terminal_observation" in a:
                    np.testing.assert_array_equal(a["terminal_observation"], b["terminal_observation"])
        episode_ends += int(done_a.sum())
    for vec in vecs:
        vec.close()
    assert episode_ends >= 4                            # both envs ended episodes and went on


def test_training_envs_pass_on_only_what_the_learner_reads():
    """The training env's info holds the mask and the few facts of TRAINING_INFO_KEYS, not the
    scene; its observations and rewards are the env's own."""
    import gymnasium as gym
    from training.train import EnvFactory
    from training.vec_envs import TRAINING_INFO_KEYS

    from training.train import training_seed

    config = resolve_config("maskable_ppo", env_sets=["time_limit=10"])["env"]
    training_env = EnvFactory(config, False, "HighwayLoop-v0")()
    plain = gym.make("HighwayLoop-v0", config=config)
    # (the training env plays its seeds in the train split)
    (obs_t, info_t), (obs_p, info_p) = training_env.reset(seed=4), plain.reset(seed=training_seed(4))
    np.testing.assert_array_equal(obs_t, obs_p)
    for action in (0, 1, 3, 0, 2):
        *step_t, info_t = training_env.step(action)
        *step_p, info_p = plain.step(action)
        np.testing.assert_array_equal(step_t[0], step_p[0])
        assert step_t[1:] == step_p[1:]
        assert set(info_t) <= set(TRAINING_INFO_KEYS) and "scene" not in info_t
        np.testing.assert_array_equal(info_t["action_mask"], info_p["action_mask"])
        assert info_t["speed"] == info_p["speed"] and info_t["overridden"] == info_p["overridden"]


def test_a_seeded_run_learns_the_same_policy_evaluated_or_not(tmp_path):
    """Two envs in worker processes, the masks from their infos, evaluations in their own process
    (sampling the policy: the trainer's generator is not theirs): the same seed trains the same
    policy bit for bit, with or without evaluations, with the envs in workers or in the trainer's
    process, and evaluates it the same way."""
    runs = {}
    for name, training in (("a", {"eval_freq": 64}), ("b", {"eval_freq": 64}),
                           ("none", {"eval_freq": 0, "vec_env": "dummy"}),
                           ("thread", {"eval_freq": 0, "vec_env": "thread"})):
        cfg = resolve_config("maskable_ppo", sets=[*TINY, "deterministic_eval=false"], env_sets=SHORT_ENV,
                             training={"timesteps": 128, "n_envs": 2, "eval_episodes": 1, "checkpoint_freq": 0,
                                       **training})
        runs[name] = train(cfg, tmp_path / name, progress=False)
    params = {name: _policy_parameters(tmp_path / name / "model.zip") for name in runs}
    for name in ("b", "none", "thread"):
        assert params[name].keys() == params["a"].keys()
        for key, value in params["a"].items():
            assert np.array_equal(value.numpy(), params[name][key].numpy()), (name, key)
    strip = [{k: v for k, v in h.items() if k != "wall_time"} for h in runs["a"]["eval_history"]]
    assert [h["timesteps"] for h in strip] == [0, 64, 128]
    assert strip == [{k: v for k, v in h.items() if k != "wall_time"} for h in runs["b"]["eval_history"]]
    assert runs["a"]["eval_process_time"] > 0 and runs["none"]["eval_history"] == []


def test_best_zip_is_the_policy_its_evaluation_measured(tmp_path):
    """The evaluation runs in another process on a snapshot; best.zip is that snapshot: driving
    it again here on the evaluation seeds measures what the run recorded for it."""
    from training.train import evaluate_model

    cfg = _tiny("maskable_ppo", timesteps=128, eval_freq=64, checkpoint_freq=0)
    metrics = train(cfg, tmp_path / "run", progress=False)
    agent = agents.make("maskable_ppo", path=str(tmp_path / "run" / "best.zip"))
    again = evaluate_model(agent.model, cfg["env"], metrics["eval_seeds"], True, "HighwayLoop-v0")
    best = {k: v for k, v in metrics["best"].items() if k not in ("timesteps", "wall_time")}
    assert again == best


def test_torch_keeps_one_thread_when_numba_starts_after_it():
    """numba's first ``set_num_threads`` starts its OpenMP pool, which resets OpenMP's (and so
    torch's) thread count: ``limit_threads`` must leave both at one whatever ran before."""
    import subprocess
    import sys

    code = ("import torch, numba; x = torch.ones(200, 200); x @ x; "
            "from training.processes import limit_threads; limit_threads(); "
            "print(torch.get_num_threads(), numba.get_num_threads())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["1", "1"]


def _kill_the_evaluation_process() -> None:
    """SIGKILL the trainer's evaluation process (its only child that is not a daemon: SB3's env
    workers are daemons)."""
    import multiprocessing as mp
    import os
    import signal

    for process in mp.active_children():
        if not process.daemon:
            os.kill(process.pid, signal.SIGKILL)
            process.join(10)


@pytest.mark.parametrize("interrupt", [True, False])
def test_an_evaluation_process_that_dies_is_dropped_only_after_a_ctrl_c(tmp_path, capsys, interrupt):
    """A Ctrl-C can end the evaluation process while it starts: the run then saves what it has
    and says which evaluation was lost. Without a Ctrl-C its death is an error, not hidden."""
    from concurrent.futures.process import BrokenProcessPool
    from stable_baselines3.common.callbacks import BaseCallback

    class KillAt64(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps == 64:
                _kill_the_evaluation_process()
                if interrupt:
                    raise KeyboardInterrupt
            return True

    cfg = _tiny("maskable_ppo", timesteps=192, eval_freq=64, checkpoint_freq=0)
    if not interrupt:
        with pytest.raises(BrokenProcessPool):
            train(cfg, tmp_path / "run", progress=False, extra_callbacks=[KillAt64()])
        return
    metrics = train(cfg, tmp_path / "run", progress=False, extra_callbacks=[KillAt64()])
    assert metrics["interrupted"] is True and metrics["timesteps"] == 64
    assert "timesteps was lost to the interrupt" in capsys.readouterr().err
    assert (tmp_path / "run" / "model.zip").is_file() and (tmp_path / "run" / "metrics.json").is_file()


@pytest.mark.parametrize("payload, reason", [(b"\x80\x02not torch at all", "the policy's weights do not load"),
                                              ("half", "PytorchStreamReader failed reading zip archive")])
def test_a_damaged_model_file_is_one_line_without_torch_advice(tmp_path, payload, reason, capsys):
    import zipfile
    out = tmp_path / "run"
    train(_tiny("ppo", timesteps=64, eval_freq=0, checkpoint_freq=0), out, progress=False)
    with zipfile.ZipFile(out / "model.zip") as archive:
        files = {name: archive.read(name) for name in archive.namelist()}
    damaged = tmp_path / "damaged.zip"
    with zipfile.ZipFile(damaged, "w") as archive:
        for name, data in files.items():
            if name == "policy.pth":
                data = data[:len(data) // 2] if payload == "half" else payload
            archive.writestr(name, data)
    capsys.readouterr()
    with pytest.raises(ValueError) as exc:
        agents.make("ppo", path=str(damaged))
    message = str(exc.value)
    assert message.startswith(f"ppo: cannot load the model {str(damaged)!r}: it is damaged") and reason in message
    assert "\n" not in message and "weights_only" not in message
    assert "weights_only" not in capsys.readouterr().err


def test_a_model_error_names_the_kind_it_was_given_as(tmp_path):
    with pytest.raises(ValueError, match=r"^maskable_ppo: model file .* does not exist"):
        agents.make("maskable_ppo", path=str(tmp_path / "missing.zip"))
    with pytest.raises(ValueError, match=r"^dqn: .* is not a stable-baselines3 model"):
        bad = tmp_path / "bad.zip"
        bad.write_bytes(b"no zip")
        agents.make("dqn", path=str(bad))


def test_the_periodic_evaluation_scores_episodes_as_the_report_does():
    from training.bridges import adapter_for
    from training.evaluation.benchmark_score import episode_score

    adapter = adapter_for("HighwayLoop-v0")
    config = adapter.check_config({"time_limit": 12.0, "traffic": "heavy"})
    measured = adapter.evaluate_policy(agents.make("fsm"), config, [5, 6])
    rows = [adapter.run_episode(agents.make("fsm"), seed, config, native_actions=False, want_trace=False)[0]
            for seed in (5, 6)]
    expected = np.mean([episode_score(row, config["road"]["speed_limit_mph"]) for row in rows])
    assert 0.0 < measured["score"] <= 1.0
    assert measured["score"] == pytest.approx(expected, abs=1e-12)


def test_best_by_score_keeps_the_evaluation_of_the_highest_score(tmp_path):
    out = tmp_path / "run"
    train(_tiny("ppo", best_by="score", eval_freq=64, eval_episodes=2), out, progress=False)
    saved = json.loads((out / "metrics.json").read_text())
    history = saved["eval_history"]
    assert len(history) == 4 and all(0.0 <= h["score"] <= 1.0 for h in history)
    top = max(h["score"] for h in history)
    assert saved["best"] == next(h for h in history if h["score"] == top)   # the first of the highest


@pytest.mark.parametrize("sets, env_id, message", [
    (["best_by=reward"], None, "training.best_by: must be one of 'speed', 'score', got 'reward'"),
    (["best_by=score"], "highway-fast-v0", "training.best_by: the benchmark score is HighwayLoop-v0's"),
])
def test_best_by_names_a_rule_the_simulator_can_measure(sets, env_id, message):
    with pytest.raises(ConfigError, match=message):
        resolve_config("ppo", sets=sets, env_id=env_id)


def test_best_by_score_ranks_the_score_first_and_an_unscored_best_gives_way():
    from training.periodic_evaluation import better

    mine = {"score": 0.90, "incidents": 0.0, "mean_speed_mph": 40.0}
    assert better(mine, {"score": 0.85, "incidents": 0.0, "mean_speed_mph": 48.0}, "score")   # faster, lower score
    assert not better(mine, {"score": 0.95, "incidents": 0.5, "mean_speed_mph": 30.0}, "score")
    assert not better(mine, {"score": 0.85, "incidents": 0.0, "mean_speed_mph": 48.0}, "speed")
    assert better(mine, {"incidents": 0.0, "mean_speed_mph": 45.0}, "score")   # a best recorded before the score
