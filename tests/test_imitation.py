"""The warm start: demonstrations recorded from a teacher, their returns, behaviour cloning under
the action mask, DAgger rounds, the ``imitation`` config section and a training run that uses it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

import agents
from envs.config import ConfigError, env_config
from envs.env import HighwayLoopEnv
from training.imitation import Demonstrations, OverrideProbe, clone, record, resolve_imitation
from training.train import _build_model, make_vec_env, resolve_config, train
from recipe_history import PREVIOUS_DEMONSTRATIONS, previous_env

SHORT = {"time_limit": 8.0, "traffic": "heavy"}
ROOT = Path(__file__).resolve().parents[1]


def test_recorded_rows_are_the_teachers_choices_on_the_episode_it_drove():
    demos = record("fsm", mixture=None, overrides=SHORT, episodes=2, first_seed=41)
    assert demos.episodes == 2 and len(demos) == 16 and demos.driven_by_teacher.all()
    assert demos.masks[np.arange(len(demos)), demos.actions].all()   # every choice was allowed
    # replay: the FSM on the same seed chooses the same and sees the same
    env, fsm = HighwayLoopEnv(config=env_config(SHORT)), agents.make("fsm")
    for e, seed in enumerate((41, 42)):
        obs, info = env.reset(seed=seed)
        fsm.reset(seed)
        rows = np.flatnonzero(demos.episode == e)
        for row in rows:
            assert np.array_equal(obs, demos.obs[row])
            action = int(fsm.act(obs, info))
            assert action == demos.actions[row]
            obs, reward, *_, info = env.step(action)
            assert reward == demos.rewards[row]
    again = record("fsm", mixture=None, overrides=SHORT, episodes=2, first_seed=41, jobs=2)
    assert np.array_equal(again.obs, demos.obs) and np.array_equal(again.actions, demos.actions)


def test_the_refusal_labels_say_what_the_filter_then_did():
    """The label of the behaviour driven is what the env's own step then reported, over episodes
    of random lane changes in heavy traffic (the filter refuses some of them)."""
    env = HighwayLoopEnv(config=env_config({"time_limit": 30.0, "traffic": "heavy"}))
    probe, rng = OverrideProbe(), np.random.default_rng(3)
    labels, outcomes = [], []
    for seed in (12, 13):
        obs, info = env.reset(seed=seed)
        done = False
        while not done:
            mask = info["action_mask"]
            refused = probe(env, None, mask)
            assert not refused[~mask].any()
            changes = np.flatnonzero(mask[1:]) + 1
            action = int(rng.choice(changes)) if len(changes) else 0
            obs, _, terminated, truncated, info = env.step(action)
            labels.append(bool(refused[action]))
            outcomes.append(info["overridden"])
            done = terminated or truncated
    assert labels == outcomes and 3 <= sum(outcomes) < len(outcomes)


def test_the_lookahead_teacher_labels_from_its_own_search_as_the_probe_does():
    env = HighwayLoopEnv(config=env_config({"time_limit": 20.0, "traffic": "heavy"}))
    teacher = agents.make("lookahead", env=env, horizon=8.0, depth=2, rollouts_per_decision=2, confirm="off")
    probe = OverrideProbe()
    obs, info = env.reset(seed=4)
    teacher.reset(4)
    done, refusals = False, 0
    while not done:
        action = int(teacher.act(obs, info))
        mask = info["action_mask"]
        assert set(teacher.first_periods) == set(np.flatnonzero(mask).tolist())
        searched = probe(env, teacher, mask)
        assert np.array_equal(searched, probe(env, None, mask))   # read off the search = driven on a copy
        refusals += int(searched.sum())
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    assert refusals > 0


def test_a_student_drives_its_share_of_a_dagger_round(tmp_path):
    cfg = resolve_config("maskable_ppo", sets=["n_steps=8", "eval_freq=0"], env_sets=[f"{k}={v}" for k, v in SHORT.items()])
    venv = make_vec_env(cfg["env"], 1, cfg["env_id"], vec_env="dummy")
    model = _build_model(cfg, venv, tmp_path)
    model.save(tmp_path / "student.zip")
    mixed = record("fsm", mixture=None, overrides=SHORT, episodes=3, first_seed=5, student=str(tmp_path / "student.zip"),
                   beta=0.5)
    share = mixed.driven_by_teacher.mean()
    assert 0.2 < share < 0.8            # each decision: the teacher's with probability beta
    alone = record("fsm", mixture=None, overrides=SHORT, episodes=3, first_seed=5, student=str(tmp_path / "student.zip"),
                   beta=0.0)
    assert not alone.driven_by_teacher.any()


def test_returns_bootstrap_a_cut_episode_and_not_a_crashed_one():
    demos = Demonstrations(obs=np.zeros((4, 1), np.float32), masks=np.ones((4, 2), bool), actions=np.zeros(4, np.int64),
                           rewards=np.array([1.0, 1.0, 2.0, 2.0]), episode=np.array([0, 0, 1, 1], np.int32),
                           terminated=np.array([False, True]))
    g = demos.returns(0.5)
    # truncated: the tail is the mean reward held for ever, 1 / (1 - 0.5) = 2
    assert g[1] == pytest.approx(1 + 0.5 * 2) and g[0] == pytest.approx(1 + 0.5 * g[1])
    assert g[3] == pytest.approx(2.0) and g[2] == pytest.approx(2 + 0.5 * 2)


def test_cloning_learns_a_rule_under_the_mask_and_reports_agreement(tmp_path):
    cfg = resolve_config("maskable_ppo", sets=["n_steps=8", "eval_freq=0"], env_sets=[f"{k}={v}" for k, v in SHORT.items()])
    venv = make_vec_env(cfg["env"], 1, cfg["env_id"], vec_env="dummy")
    model = _build_model(cfg, venv, tmp_path)
    rng = np.random.default_rng(0)
    n, dim = 3000, venv.observation_space.shape[0]
    obs = rng.uniform(-1, 1, (n, dim)).astype(np.float32)
    masks = np.ones((n, 5), bool)
    masks[:, 3:] = False                              # behaviours 3 and 4 never allowed
    actions = np.where(obs[:, 0] > 0.3, 1, np.where(obs[:, 1] > 0.5, 2, 0)).astype(np.int64)
    demos = Demonstrations(obs=obs, masks=masks, actions=actions, rewards=np.ones(n), episode=np.arange(n) // 100,
                           terminated=np.zeros(n // 100, bool), driven_by_teacher=np.ones(n, bool))
    history = clone(model, demos, epochs=15, batch_size=128, learning_rate=3e-3, gamma=0.9, seed=1)
    last = history[-1]
    assert last["held_out_agreement"] > 0.9 and last["held_out_change_recall"] > 0.8
    assert history[0]["loss"] > last["loss"]
    with torch.no_grad():
        probs = model.policy.get_distribution(torch.as_tensor(obs[:50]), action_masks=masks[:50]).distribution.probs
    assert float(probs[:, 3:].max()) == 0.0           # the mask holds in the cloned policy


def test_the_refusal_loss_steers_the_student_off_what_the_filter_refuses(tmp_path):
    """The teacher changes lane (2) at 75 % of the rows with obs[0] > 0, whatever obs[1] says; the
    filter refused that change wherever obs[1] > 0. Cloning alone copies the change there; with
    the refusal loss the student keeps its lane there and still changes where it is let through."""
    cfg = resolve_config("maskable_ppo", sets=["n_steps=8", "eval_freq=0"], env_sets=[f"{k}={v}" for k, v in SHORT.items()])
    venv = make_vec_env(cfg["env"], 1, cfg["env_id"], vec_env="dummy")
    rng = np.random.default_rng(0)
    n, dim = 4000, venv.observation_space.shape[0]
    obs = np.zeros((n, dim), np.float32)
    obs[:, :2] = rng.uniform(-1, 1, (n, 2))
    masks = np.ones((n, 5), bool)
    wants = obs[:, 0] > 0
    actions = np.where(wants & (rng.random(n) < 0.75), 2, 0).astype(np.int64)
    refused = np.zeros((n, 5), bool)
    refused[:, 2] = (obs[:, 1] > 0) & (actions != 2)
    demos = Demonstrations(obs=obs, masks=masks, actions=actions, rewards=np.ones(n), episode=np.arange(n) // 100,
                           terminated=np.zeros(n // 100, bool), refused=refused)
    chosen = {}
    for weight in (0.0, 5.0):
        model = _build_model(cfg, venv, tmp_path / str(weight))
        history = clone(model, demos, epochs=30, batch_size=128, learning_rate=3e-3, gamma=0.9, seed=1,
                        refusal_weight=weight)
        with torch.no_grad():
            dist = model.policy.get_distribution(torch.as_tensor(obs), action_masks=masks)
            chosen[weight] = dist.distribution.logits.argmax(dim=1).numpy()
        chosen[weight, "held"] = history[-1]["held_out_refused_choices"]
    refused_zone, open_zone = wants & (obs[:, 1] > 0), wants & (obs[:, 1] <= 0)
    assert (chosen[0.0][refused_zone] == 2).mean() > 0.8            # cloning alone: the refused change
    assert (chosen[5.0][refused_zone] == 2).mean() < 0.2            # taught: kept the lane there
    assert (chosen[5.0][open_zone] == 2).mean() > 0.8               # and still changes where it may
    assert chosen[5.0, "held"] < 0.01 < 0.04 < chosen[0.0, "held"]  # as the held-out rows report it


def test_the_imitation_section_is_checked():
    with pytest.raises(ConfigError, match="imitation.teachr"):
        resolve_imitation({"teachr": "fsm"})
    with pytest.raises(ConfigError, match="imitation.teacher"):
        resolve_imitation({"teacher": "oracle"})
    with pytest.raises(ConfigError, match="imitation.episodes"):
        resolve_imitation({"episodes": 0})
    with pytest.raises(ConfigError, match="imitation.demonstrations"):
        resolve_imitation({"demonstrations": "no/such/file.npz"})
    with pytest.raises(ConfigError, match="imitation.refusal_weight"):
        resolve_imitation({"refusal_weight": -1.0})
    with pytest.raises(ConfigError, match="imitation.final_fit"):
        resolve_imitation({"final_fit": "new"})
    with pytest.raises(ConfigError, match="imitation.anchor_steps"):
        resolve_imitation({"anchor_steps": -1})
    with pytest.raises(ConfigError, match="dqn has none"):
        resolve_config("dqn", sets=["imitation.teacher=fsm"])
    assert resolve_config("maskable_ppo")["imitation"] is None


def test_a_training_run_starts_from_the_cloned_teacher(tmp_path):
    sets = ["timesteps=32", "n_steps=16", "eval_freq=0", "checkpoint_freq=0", "vec_env=dummy", "imitation.teacher=fsm",
            "imitation.episodes=2", "imitation.epochs=2", "imitation.jobs=1", "imitation.dagger_rounds=1",
            "imitation.dagger_episodes=1"]
    cfg = resolve_config("maskable_ppo", sets=sets, env_sets=[f"{k}={v}" for k, v in SHORT.items()],
                         training={"n_envs": 1})
    metrics = train(cfg, tmp_path / "run", progress=False)
    run = tmp_path / "run"
    demos = Demonstrations.load(run / "demonstrations.npz")
    assert demos.episodes == 3 and metrics["imitation"]["decisions"] == len(demos)
    assert demos.refused.shape == demos.masks.shape and not demos.refused[~demos.masks].any()
    assert (run / "warm_start.zip").is_file() and (run / "model.zip").is_file()
    assert json.loads((run / "metrics.json").read_text())["imitation"]["teacher"] == "fsm"
    # the saved demonstrations can start another run without recording
    cfg2 = resolve_config("maskable_ppo", sets=sets[:5] + [f"imitation.demonstrations={run / 'demonstrations.npz'}",
                                                          "imitation.episodes=0", "imitation.epochs=1"],
                          env_sets=[f"{k}={v}" for k, v in SHORT.items()], training={"n_envs": 1})
    assert train(cfg2, tmp_path / "run2", progress=False)["imitation"]["decisions"] == len(demos)


def _rule_demonstrations(dim: int, n: int = 3000, seed: int = 0) -> Demonstrations:
    """Demonstrations of a rule of the first two entries of the observation (1 where obs[0] > 0.3,
    else 2 where obs[1] > 0.5, else 0), on random observations: what no env's reward teaches."""
    obs = np.random.default_rng(seed).uniform(-1, 1, (n, dim)).astype(np.float32)
    actions = np.where(obs[:, 0] > 0.3, 1, np.where(obs[:, 1] > 0.5, 2, 0)).astype(np.int64)
    return Demonstrations(obs=obs, masks=np.ones((n, 5), bool), actions=actions, rewards=np.ones(n),
                          episode=np.arange(n) // 100, terminated=np.zeros(n // 100, bool))


def test_the_anchor_keeps_teaching_the_teacher_during_fine_tuning(tmp_path):
    """Fine-tuning with ``anchor_steps`` goes on fitting the demonstrations after every PPO update:
    from a warm start that barely learned the rule, the anchored run ends up following it on
    fresh observations; the same run without the anchor does not."""
    from sb3_contrib import MaskablePPO

    from training.imitation import agreement
    dim = HighwayLoopEnv(env_config(SHORT)).observation_space.shape[0]
    _rule_demonstrations(dim).save(tmp_path / "rule.npz")
    probe = _rule_demonstrations(dim, n=500, seed=1)
    agree = {}
    for steps in (0, 80):
        sets = ["timesteps=64", "n_steps=16", "eval_freq=0", "checkpoint_freq=0", "vec_env=dummy", "learning_rate=3e-3",
                f"imitation.demonstrations={tmp_path / 'rule.npz'}", "imitation.episodes=0", "imitation.epochs=1",
                "imitation.learning_rate=1e-6", "imitation.batch_size=128", f"imitation.anchor_steps={steps}"]
        cfg = resolve_config("maskable_ppo", sets=sets, env_sets=[f"{k}={v}" for k, v in SHORT.items()],
                             training={"n_envs": 1})
        train(cfg, tmp_path / f"run{steps}", progress=False)
        policy = MaskablePPO.load(tmp_path / f"run{steps}" / "model.zip", device="cpu").policy
        agree[steps] = agreement(policy, True, torch.as_tensor(probe.obs), torch.as_tensor(probe.actions),
                                 torch.as_tensor(probe.masks))["agreement"]
    assert agree[80] > 0.85 > 0.6 > agree[0]


def test_an_anchor_needs_the_runs_demonstrations(tmp_path):
    from training.train import _anchor
    cfg = resolve_config("maskable_ppo", sets=["imitation.teacher=fsm", "imitation.anchor_steps=8"])
    with pytest.raises(ConfigError, match="no demonstrations.npz to anchor"):
        _anchor(cfg, tmp_path)
    assert _anchor(resolve_config("maskable_ppo", sets=["imitation.teacher=fsm"]), tmp_path) == []


def test_a_fresh_final_fit_is_one_fit_on_the_whole_recording(tmp_path):
    """``final_fit: fresh`` fits the policy after the last DAgger round from its initial weights:
    the warm start is then, weight for weight, what one fit of the saved recording gives a new run;
    ``continue`` (fitted on top of the earlier fits) is not."""
    from sb3_contrib import MaskablePPO
    sets = ["timesteps=16", "n_steps=16", "eval_freq=0", "checkpoint_freq=0", "vec_env=dummy", "imitation.teacher=fsm",
            "imitation.episodes=2", "imitation.epochs=2", "imitation.jobs=1", "imitation.dagger_rounds=1",
            "imitation.dagger_episodes=1"]
    env_sets = [f"{k}={v}" for k, v in SHORT.items()]

    def warm_start_weights(run: str, extra: list[str]) -> list[torch.Tensor]:
        cfg = resolve_config("maskable_ppo", sets=sets + extra, env_sets=env_sets, training={"n_envs": 1})
        train(cfg, tmp_path / run, progress=False)
        return list(MaskablePPO.load(tmp_path / run / "warm_start.zip", device="cpu").policy.state_dict().values())

    fresh = warm_start_weights("fresh", ["imitation.final_fit=fresh"])
    once = warm_start_weights("once", [f"imitation.demonstrations={tmp_path / 'fresh' / 'demonstrations.npz'}",
                                       "imitation.episodes=0", "imitation.dagger_rounds=0"])
    kept = warm_start_weights("continue", [])
    assert all(torch.equal(a, b) for a, b in zip(fresh, once, strict=True))
    assert not all(torch.equal(a, b) for a, b in zip(kept, once, strict=True))


def test_the_recipe_config_and_the_shipped_policies_fit_the_env():
    cfg = resolve_config(config_file=str(ROOT / "configs" / "imitation.yaml"))
    im = cfg["imitation"]
    assert im["teacher"] == "lookahead" and im["dagger_rounds"] == 3 and im["refusal_weight"] == 10.0
    assert im["final_fit"] == "continue" and im["anchor_steps"] == 0   # the shipped seeds' fits
    assert im["teacher_config"] == {"horizon": 15.0, "confirm_screen": 2, "refusal_memory": 10}
    assert cfg["env"]["reward"]["override"] == -3.0 and cfg["env"]["reward"]["exit_taken"] == 100.0
    assert cfg["env"]["reward"]["lane_change"] == -0.1
    assert {"exit-heavy", "exit-deadline", "work-zone", "closure-exit", "ramp-exit"} <= set(cfg["mixture"]["scenarios"])
    env = HighwayLoopEnv(config=env_config({"time_limit": 6.0, "traffic": "heavy"}))
    shipped = [f"maskable_ppo_imitation_tasks_seed{n}" for n in range(1, 6)]
    for name in ("maskable_ppo_imitation", "maskable_ppo_imitation_nocharge", *shipped, f"{shipped[2]}_cloned"):
        driver = agents.make("maskable_ppo", path=str(ROOT / "models" / f"{name}.zip"), env=env)
        obs, info = env.reset(seed=3)
        done = False
        while not done:
            action = int(driver.act(obs, info))
            assert info["action_mask"][action]          # the masked policy only asks for allowed behaviours
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        assert not terminated                          # no collision, still on the road


def test_the_baseline_configs_train_on_the_recipes_mixture():
    recipe = resolve_config(config_file=str(ROOT / "configs" / "imitation.yaml"))
    ppo = resolve_config(config_file=str(ROOT / "configs" / "imitation_ppo.yaml"))
    assert ppo["algo"] == "ppo" and {**ppo, "algo": "maskable_ppo"} == recipe   # the recipe but for the masks
    a2c = resolve_config(config_file=str(ROOT / "configs" / "imitation_a2c.yaml"))
    dqn = resolve_config(config_file=str(ROOT / "configs" / "dqn_recipe.yaml"))
    assert (a2c["algo"], dqn["algo"]) == ("a2c", "dqn")
    # A2C and DQN reproduce their shipped rows: trained with the recipe's previous demonstrations and
    # lane-change charge (the default), the rest the recipe's
    assert a2c["imitation"] == {**recipe["imitation"], **PREVIOUS_DEMONSTRATIONS} and dqn.get("imitation") is None
    assert a2c["env"] == previous_env(recipe)
    charge = recipe["env"]["reward"]["override"]
    dqn_env = {**previous_env(recipe), "reward": {**previous_env(recipe)["reward"], "override": -5.0}}
    assert dqn["env"] == dqn_env and -5.0 < charge < 0  # dqn charged more
    for cfg in (a2c, dqn):
        assert cfg["mixture"] == recipe["mixture"]
        assert cfg["training"]["eval_episodes"] == len(recipe["mixture"]["scenarios"])


def test_a_recording_of_another_observation_is_refused_by_name(tmp_path):
    """Demonstrations recorded with the task's observation entries cannot start a run without
    them: the error names the file and both widths before anything is fitted."""
    dim = HighwayLoopEnv(env_config(SHORT)).observation_space.shape[0]
    _rule_demonstrations(dim + 10, n=200).save(tmp_path / "wide.npz")
    sets = ["timesteps=16", "n_steps=16", "eval_freq=0", "checkpoint_freq=0", "vec_env=dummy",
            f"imitation.demonstrations={tmp_path / 'wide.npz'}", "imitation.episodes=0"]
    cfg = resolve_config("maskable_ppo", sets=sets, env_sets=[f"{k}={v}" for k, v in SHORT.items()],
                         training={"n_envs": 1})
    with pytest.raises(ConfigError, match=rf"wide\.npz.* {dim + 10} entries .* has {dim} and 5"):
        train(cfg, tmp_path / "run", progress=False)
    assert not (tmp_path / "run" / "model.zip").exists()
