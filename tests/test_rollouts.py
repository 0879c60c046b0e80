"""The trainer's lean policy step and rollout collection against SB3's own, and the split vector
env's calls and failures."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest
import torch as th

from agents.policy_step import PolicyStep
from training.train import EnvFactory, resolve_config, subprocess_start_method, train


def _policy(algo: str, arch=(64, 64), activation=th.nn.Tanh):
    import gymnasium as gym
    import sb3_contrib
    import stable_baselines3

    cls = sb3_contrib.MaskablePPO if algo == "maskable_ppo" else stable_baselines3.PPO
    env = gym.make("CartPole-v1")
    env.action_space = gym.spaces.Discrete(5)   # five behaviours, like HighwayLoop-v0
    model = cls("MlpPolicy", env, device="cpu", seed=3, policy_kwargs={"net_arch": list(arch), "activation_fn": activation})
    return model.policy


def _batch(rng, n=6):
    obs = th.as_tensor(rng.normal(size=(n, 4)).astype(np.float32))
    masks = rng.random((n, 5)) < 0.6
    masks[np.arange(n), rng.integers(0, 5, n)] = True   # at least one behaviour allowed
    return obs, masks


@pytest.mark.parametrize("activation", [th.nn.Tanh, th.nn.ReLU])
def test_the_policy_step_samples_and_scores_what_the_masked_policy_forward_does(activation):
    """Same torch random state, same batch and masks: the same sampled behaviours, values and
    log-probabilities as MaskableActorCriticPolicy.forward, bit for bit; the most likely
    behaviour is its deterministic one; masked-out behaviours are never drawn."""
    policy = _policy("maskable_ppo", activation=activation)
    step = PolicyStep(policy)
    assert step.supported
    rng = np.random.default_rng(0)
    drawn = []
    for k in range(30):
        obs, masks = _batch(rng)
        with th.no_grad():
            th.manual_seed(k)
            ours = step(obs, masks)
            th.manual_seed(k)
            theirs = policy(obs, action_masks=masks)
            best_ours = step(obs, masks, deterministic=True)[0]
            best_theirs = policy(obs, deterministic=True, action_masks=masks)[0]
            th.manual_seed(k)
            without_values = step(obs, masks, values=False)   # what a driver asks: no value network
        for a, b in zip(ours, theirs, strict=True):
            assert th.equal(a.reshape(b.shape), b)
        assert th.equal(best_ours, best_theirs)
        assert without_values[1] is None
        assert th.equal(without_values[0], ours[0]) and th.equal(without_values[2], ours[2])
        drawn.append(ours[0].numpy())
        assert masks[np.arange(len(masks)), ours[0].numpy()].all()
    assert len(np.unique(np.concatenate(drawn))) == 5       # every behaviour came up somewhere


def test_the_policy_step_of_an_unmasked_ppo_policy_is_its_forward():
    policy = _policy("ppo", arch=(32,))
    step = PolicyStep(policy)
    obs, _ = _batch(np.random.default_rng(1), n=8)
    with th.no_grad():
        th.manual_seed(5)
        ours = step(obs)
        th.manual_seed(5)
        theirs = policy(obs)
    for a, b in zip(ours, theirs, strict=True):
        assert th.equal(a.reshape(b.shape), b)


def test_a_policy_it_cannot_step_is_stepped_by_its_own_forward():
    """A features extractor other than Flatten: PolicyStep says so, and its answers are the
    policy's forward's (the same draws for the same torch random state)."""
    policy = _policy("maskable_ppo")
    policy.features_extractor = th.nn.Identity()   # not a FlattenExtractor (the same features here)
    step = PolicyStep(policy)
    assert not step.supported
    obs, masks = _batch(np.random.default_rng(4))
    with th.no_grad():
        th.manual_seed(2)
        ours = step(obs, masks)
        th.manual_seed(2)
        theirs = policy(obs, action_masks=masks)
    for a, b in zip(ours, theirs, strict=True):
        assert th.equal(a, b)


ACTIVATIONS = [th.nn.Tanh, th.nn.ReLU, th.nn.ELU, th.nn.LeakyReLU]


@pytest.mark.parametrize("activation", ACTIVATIONS)
def test_the_rollout_policy_scores_as_the_torch_policy_does(activation):
    """The numpy copy's values and log-probabilities of the behaviours it draws are the torch
    policy's (masked distribution included) to float32 rounding, for every activation the
    configs offer."""
    from training.rollouts import RolloutPolicy

    policy = _policy("maskable_ppo", arch=(64, 32), activation=activation)
    copy = RolloutPolicy.of(policy)
    assert copy is not None
    rng = np.random.default_rng(2)
    for _ in range(20):
        obs, masks = _batch(rng, n=7)
        actions, values, log_probs = copy(obs.numpy(), masks, rng.random(7))
        with th.no_grad():
            their_values, their_log_probs, _ = policy.evaluate_actions(obs, th.as_tensor(actions), action_masks=masks)
        np.testing.assert_allclose(values, their_values.numpy(), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(log_probs, their_log_probs.numpy(), rtol=1e-5, atol=1e-5)


def test_the_rollout_policy_draws_from_the_masked_distribution():
    """Over many draws for one observation, each allowed behaviour comes up as often as the
    policy's probability says (within 4 standard errors), and a masked one never."""
    from training.rollouts import RolloutPolicy

    policy = _policy("maskable_ppo")
    copy = RolloutPolicy.of(policy)
    rng = np.random.default_rng(8)
    obs = th.as_tensor(rng.normal(size=(1, 4)).astype(np.float32) * 3)
    mask = np.array([[True, False, True, True, False]])
    n = 40_000
    actions, _, _ = copy(np.repeat(obs.numpy(), n, axis=0), np.repeat(mask, n, axis=0), rng.random(n))
    with th.no_grad():
        probs = policy.get_distribution(obs, action_masks=mask).distribution.probs.numpy()[0]
    counts = np.bincount(actions, minlength=5)
    assert counts[~mask[0]].sum() == 0
    frequencies = counts / n
    stderr = np.sqrt(probs * (1 - probs) / n)
    assert np.all(np.abs(frequencies - probs)[mask[0]] <= 4 * stderr[mask[0]] + 1e-9)
    assert probs[mask[0]].min() > 0.01                     # the check covers every allowed behaviour


def test_policies_the_copy_cannot_take_are_stepped_in_torch():
    """No numpy copy of a policy with an unknown activation or features extractor: the
    collection then steps the torch policy (PolicyStep)."""
    from training.rollouts import RolloutPolicy

    assert RolloutPolicy.of(_policy("maskable_ppo", activation=th.nn.SiLU)) is None
    policy = _policy("maskable_ppo")
    policy.features_extractor = th.nn.Identity()
    assert RolloutPolicy.of(policy) is None


def _trained(out, vec_env: str, seed: int = 0, activation: str = "tanh"):
    import sb3_contrib

    cfg = resolve_config("maskable_ppo", sets=["n_steps=256", "batch_size=128", "n_epochs=2",
                                               f"policy_kwargs.activation_fn={activation}"],
                         env_sets=["time_limit=40"],
                         training={"timesteps": 1024, "eval_freq": 0, "checkpoint_freq": 0, "vec_env": vec_env,
                                   "seed": seed})
    train(cfg, out, overwrite=True, progress=False)
    return sb3_contrib.MaskablePPO.load(out / "model.zip", device="cpu").policy.state_dict()


def test_a_seeded_run_is_the_same_run_with_the_envs_split_or_not(tmp_path):
    """Two updates with time-limited episodes (the time-limit bootstrap runs): the same seed
    learns the same parameters with the envs split between two processes or all in one, and
    another seed learns others."""
    split = _trained(tmp_path / "split", "split")
    together = _trained(tmp_path / "together", "dummy")
    other = _trained(tmp_path / "other", "split", seed=1)
    for name in split:
        assert th.equal(split[name], together[name]), name
    assert not th.equal(split["action_net.weight"], other["action_net.weight"])


@pytest.mark.parametrize("activation, stepped_in", [(th.nn.Tanh, "numpy"), (th.nn.SiLU, "torch")])
def test_a_collected_rollout_holds_the_policys_own_values_and_log_probabilities(activation, stepped_in):
    """One rollout of 2 HighwayLoop-v0 envs: every stored log-probability and value is what the
    policy's evaluate_actions gives for the stored observation, behaviour and mask (to float32
    rounding), no stored behaviour is masked, and the policy was stepped by the numpy copy, or
    by torch (PolicyStep) for an activation the copy does not know."""
    from unittest import mock

    from training.rollouts import MaskablePPO
    from training.train import make_vec_env

    config = resolve_config("maskable_ppo", env_sets=["time_limit=10"])["env"]
    venv = make_vec_env(config, 2, "HighwayLoop-v0", masks_from_info=True, vec_env="dummy")
    model = MaskablePPO("MlpPolicy", venv, n_steps=24, batch_size=24, device="cpu", seed=0,
                        policy_kwargs={"activation_fn": activation})
    _, callback = model._setup_learn(48, callback=None)
    callback.on_training_start(locals(), globals())
    with mock.patch.object(PolicyStep, "__call__", autospec=True, side_effect=PolicyStep.__call__) as torch_steps:
        assert model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=24)
    venv.close()
    assert torch_steps.call_count == (24 if stepped_in == "torch" else 0)
    buf = model.rollout_buffer
    obs = th.as_tensor(buf.observations.reshape(48, -1))
    actions = th.as_tensor(buf.actions.reshape(48))
    masks = buf.action_masks.reshape(48, -1).astype(bool)
    assert masks[np.arange(48), buf.actions.reshape(48).astype(int)].all()
    with th.no_grad():
        values, log_probs, _ = model.policy.evaluate_actions(obs, actions, action_masks=masks)
    np.testing.assert_allclose(buf.log_probs.reshape(48), log_probs.numpy(), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(buf.values.reshape(48), values.numpy().reshape(48), rtol=1e-5, atol=1e-5)
    assert len(np.unique(buf.actions)) >= 2                # the behaviours were drawn, not constant


def test_the_ppo_agent_acts_as_the_models_predict(tmp_path):
    """The agent's policy step picks what MaskablePPO.predict picks, observation by observation
    along an episode, deterministic and sampled (the same seed)."""
    import gymnasium as gym
    import sb3_contrib

    import envs  # noqa: F401
    from agents.ppo import PpoAgent

    model = sb3_contrib.MaskablePPO("MlpPolicy", gym.make("HighwayLoop-v0", config={"time_limit": 20}),
                                    device="cpu", seed=0)
    path = tmp_path / "policy.zip"
    model.save(path)
    reference = sb3_contrib.MaskablePPO.load(path, device="cpu")
    env = gym.make("HighwayLoop-v0", config={"time_limit": 20})
    for deterministic in (True, False):
        agent = PpoAgent(str(path), deterministic=deterministic)
        obs, info = env.reset(seed=4)
        agent.reset(seed=9)
        chosen = []
        for _ in range(20):
            state = th.get_rng_state()      # both draw from torch's global generator: the same draw
            ours = agent.action(obs, info)
            th.set_rng_state(state)
            theirs, _ = reference.predict(obs, deterministic=deterministic, action_masks=info["action_mask"])
            assert ours == int(theirs)
            chosen.append(ours)
            obs, _, terminated, truncated, info = env.step(ours)
            if terminated or truncated:
                break
        assert len(chosen) >= 10


# --- the split vector env ----------------------------------------------------------------------

def _split(n_local=1, n_remote=2, **env_sets):
    from training.split_vec_env import SplitVecEnv

    config = resolve_config("maskable_ppo", env_sets=[f"{k}={v}" for k, v in env_sets.items()])["env"]
    return SplitVecEnv([EnvFactory(config, False, "HighwayLoop-v0") for _ in range(n_local)],
                       [EnvFactory(config, True, "HighwayLoop-v0") for _ in range(n_remote)],
                       start_method=subprocess_start_method())


def test_the_split_vec_env_answers_each_env_for_itself_in_order():
    """Attributes, methods and wrapper checks reach env i whichever process holds it, and come
    back in the order asked; seeds reach the right envs (env i starts from seed + i)."""
    from stable_baselines3.common.monitor import Monitor

    vec = _split(time_limit=5)
    try:
        vec.seed(20)
        obs = vec.reset()
        assert obs.shape == (3, *vec.observation_space.shape)
        vec.set_attr("tag", "remote", indices=[2])
        vec.set_attr("tag", "local", indices=[0])
        assert vec.get_attr("tag", indices=[2, 0]) == ["remote", "local"]
        assert vec.env_is_wrapped(Monitor) == [True, True, True]
        masks = vec.env_method("action_masks", indices=[1, 0])
        assert all(m.shape == (5,) for m in masks)
        # the same seeds give the same first observations as three fresh envs
        config = resolve_config("maskable_ppo", env_sets=["time_limit=5"])["env"]
        for i in range(3):
            alone, _ = EnvFactory(config, False, "HighwayLoop-v0")().reset(seed=20 + i)
            np.testing.assert_array_equal(obs[i], alone)
        assert len(vec.reset_infos) == 3 and all("action_mask" in info for info in vec.reset_infos)
    finally:
        vec.close()
    vec.close()   # closing twice is harmless


@pytest.fixture
def pair():
    """A split vector env of two envs, one in this process and one in the worker, reset."""
    vec = _split(n_remote=1)
    vec.reset()
    yield vec
    vec.close()


def test_messages_larger_than_the_shared_buffer_go_through_the_pipe(pair):
    """A command and a reply of several MB each (more than the buffer holds) arrive whole, and
    the channel goes on working after them; asking whether the envs have a method does not ship
    the env."""
    from training.split_vec_env import BUFFER_BYTES

    blob = np.arange(BUFFER_BYTES // 2, dtype=np.float64)      # 4 bytes more per entry than fits
    pair.set_attr("blob", blob, indices=[1])
    np.testing.assert_array_equal(pair.get_attr("blob", indices=[1])[0], blob)
    assert pair.has_attr("action_masks") and not pair.has_attr("no_such_thing")
    obs, *_ = pair.step(np.zeros(2, dtype=np.int64))
    assert obs.shape == (2, *pair.observation_space.shape)


def test_an_error_in_the_worker_comes_back_with_its_traceback(pair):
    with pytest.raises(RuntimeError, match="an env in the worker process failed:(.|\n)*no_such_method"):
        pair.env_method("no_such_method", indices=[1])
    assert len(pair.env_method("action_masks")) == 2          # the worker goes on answering


def test_a_worker_that_dies_is_reported_with_its_exit_code(pair):
    from training.split_vec_env import WorkerDied

    os.kill(pair._worker.pid, signal.SIGKILL)
    pair._worker.join(timeout=10)
    with pytest.raises(WorkerDied, match=f"exit code {-signal.SIGKILL}"):
        pair.step(np.zeros(2, dtype=np.int64))


def test_an_env_the_worker_cannot_build_is_named_by_the_error():
    """A bad config in the worker's env factory: the split env raises the env's own error text
    (with the worker's traceback), not a hang or a bare exit code."""
    from training.split_vec_env import SplitVecEnv

    config = resolve_config("maskable_ppo")["env"]
    bad = dict(config, no_such_key=1)
    with pytest.raises(RuntimeError, match="an env in the worker process failed:(.|\n)*no_such_key"):
        SplitVecEnv([EnvFactory(config, False, "HighwayLoop-v0")], [EnvFactory(bad, True, "HighwayLoop-v0")],
                    start_method=subprocess_start_method())


def test_a_split_needs_envs_on_both_sides():
    from training.split_vec_env import SplitVecEnv

    with pytest.raises(ValueError, match="at least one env in this process and one in the worker"):
        SplitVecEnv([], [lambda: None])
